//! Scene loading: every bad input gives one error naming the file and line with a
//! recognisable cause; the shipped scenes load, face the right way and have the patch counts
//! the paper's scenes have.

mod common;

use common::*;
use glam::DVec3;
use miprad::scene::{Polygon, Scene, Warning, WarningKind};
use std::path::{Path, PathBuf};

/// Writes `files` (name, contents) into a fresh directory; returns the path of the first.
fn write(name: &str, files: &[(&str, &[u8])]) -> PathBuf {
    let dir = temp_dir(name);
    for (file, text) in files {
        std::fs::write(dir.join(file), text).unwrap();
    }
    dir.join(files[0].0)
}

/// A material library with an emitter `lamp` and a reflector `grey`.
const MTL: &str = "newmtl lamp\nKd 0.5 0.5 0.5\nKe 1 1 1\n\nnewmtl grey\nKd 0.5 0.5 0.5\n";

/// An OBJ whose one face emits, for variations.
const GOOD: &str = "mtllib s.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl lamp\nf 1 2 3 4\n";

/// 1-based number of the first line of `text` that is `line`.
fn line_of(text: &str, line: &str) -> usize {
    1 + text
        .lines()
        .position(|l| l == line)
        .unwrap_or_else(|| panic!("'{line}' not in the fixture"))
}

fn load(path: &Path) -> miprad::Result<Scene> {
    Scene::load(path)
}

/// Loads `obj` with the standard MTL and returns the error text.
fn obj_error(name: &str, obj: &str) -> String {
    let path = write(
        name,
        &[("s.obj", obj.as_bytes()), ("s.mtl", MTL.as_bytes())],
    );
    match load(&path) {
        Ok(s) => panic!(
            "{name}: loaded {} polygons, expected an error",
            s.polygons.len()
        ),
        Err(e) => e.to_string(),
    }
}

/// Loads the standard OBJ with `mtl` and returns the error text.
fn mtl_error(name: &str, mtl: &str) -> String {
    let path = write(
        name,
        &[("s.obj", GOOD.as_bytes()), ("s.mtl", mtl.as_bytes())],
    );
    match load(&path) {
        Ok(_) => panic!("{name}: loaded, expected an error"),
        Err(e) => e.to_string(),
    }
}

/// The error names `file:line` and contains every `cause` fragment.
fn assert_error(err: &str, file: &str, line: Option<usize>, cause: &[&str]) {
    let location = match line {
        Some(l) => format!("{file}:{l}: "),
        None => format!("{file}: "),
    };
    assert!(
        err.contains(&location),
        "error '{err}' does not name '{location}'"
    );
    for c in cause {
        assert!(err.contains(c), "error '{err}' does not mention '{c}'");
    }
}

/// Loads `obj` with the standard MTL, expecting success.
fn load_ok(name: &str, obj: &str) -> Scene {
    let path = write(
        name,
        &[("s.obj", obj.as_bytes()), ("s.mtl", MTL.as_bytes())],
    );
    load(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

// ---- bad OBJ input ---------------------------------------------------------------------

#[test]
fn unreadable_file() {
    let path = temp_dir("unreadable").join("missing.obj");
    let err = load(&path).unwrap_err().to_string();
    assert!(
        err.contains("missing.obj") && err.contains("No such file"),
        "{err}"
    );
    let dir = temp_dir("a_directory.obj");
    let err = load(&dir).unwrap_err().to_string();
    assert!(err.contains("a_directory.obj"), "{err}");
}

#[test]
fn binary_file_is_not_an_obj() {
    let bytes = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR";
    let path = write("binary", &[("s.obj", bytes)]);
    let err = load(&path).unwrap_err().to_string();
    assert_error(&err, "s.obj", Some(3), &["not a text file", "binary"]);
    let path = write("latin1", &[("s.obj", b"# caf\xe9\nv 0 0 0\n")]);
    let err = load(&path).unwrap_err().to_string();
    assert_error(&err, "s.obj", Some(1), &["UTF-8"]);
}

#[test]
fn text_without_obj_statements_is_not_an_obj() {
    let text = "# notes\nHello world, this is a README\nv 0 0 0\n";
    let err = obj_error("readme", text);
    assert_error(&err, "s.obj", Some(2), &["not an OBJ file", "'Hello'"]);
}

#[test]
fn non_finite_coordinate() {
    for bad in ["nan", "inf", "-infinity", "1e999"] {
        let obj = format!("mtllib s.mtl\nv 0 0 0\nv 1 {bad} 0\nv 0 1 0\nusemtl lamp\nf 1 2 3\n");
        let err = obj_error("nonfinite", &obj);
        assert_error(&err, "s.obj", Some(3), &["not finite"]);
    }
    let err = obj_error("nan_number", "v 0 zero 0\n");
    assert_error(&err, "s.obj", Some(1), &["'zero' is not a number"]);
    let err = obj_error("short_v", "# x\nv 0 1\n");
    assert_error(
        &err,
        "s.obj",
        Some(2),
        &["needs 3 or 4 or 6 numbers, found 2"],
    );
    let err = obj_error("w_zero", "v 1 2 3 0\n");
    assert_error(&err, "s.obj", Some(1), &["w = 0"]);
}

#[test]
fn index_out_of_range() {
    let obj = format!("{GOOD}f 1 2 9\n");
    let err = obj_error("index_range", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 2 9")),
        &["index 9 out of range", "4 vertices"],
    );
    let obj = format!("{GOOD}f -1 -2 -7\n");
    let err = obj_error("relative_range", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f -1 -2 -7")),
        &["relative vertex index -7 out of range"],
    );
    let obj = format!("{GOOD}f 0 1 2\n");
    let err = obj_error("index_zero", &obj);
    assert_error(&err, "s.obj", Some(line_of(&obj, "f 0 1 2")), &["index 0"]);
    let obj = format!("{GOOD}f 1 2 x/1\n");
    let err = obj_error("index_text", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 2 x/1")),
        &["'x' is not a vertex index"],
    );
    let obj = format!("{GOOD}f 1 2\n");
    let err = obj_error("two_corners", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 2")),
        &["2 corners, needs at least 3"],
    );
}

#[test]
fn zero_area_and_degenerate_faces() {
    let base = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nv 1 1 0\n";
    let obj = format!("{base}f 1 2 4\nf 1 2 3\n");
    let err = obj_error("collinear", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 2 3")),
        &["zero-area face"],
    );
    let obj = format!("{base}f 1 2 4\nf 1 2 1\n");
    let err = obj_error("repeated", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 2 1")),
        &["degenerate", "vertex 1 is used twice"],
    );
    let obj = format!("{base}v 1e-13 0 0\nf 1 2 4\nf 1 6 2 5\n");
    let err = obj_error("coincident", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 6 2 5")),
        &["degenerate", "coincide"],
    );
    // A bow tie: corners 1 2 5 4 cross.
    let obj = format!("{base}f 1 5 2 4\n");
    let err = obj_error("bowtie", &obj);
    assert_error(&err, "s.obj", Some(line_of(&obj, "f 1 5 2 4")), &[]);
    assert!(
        err.contains("self-intersecting") || err.contains("zero-area"),
        "{err}"
    );
    // An asymmetric bow tie has area but does not turn once.
    let obj = format!("{base}v 2 1 0\nv 0 2 0\nf 1 6 3 7\n");
    let err = obj_error("skew_bowtie", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "f 1 6 3 7")),
        &["self-intersecting"],
    );
}

#[test]
fn strongly_non_planar_face() {
    let obj = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 1 0 0\nv 1 1 0.2\nv 0 1 0\nf 1 2 3 4\n";
    let err = obj_error("nonplanar", obj);
    assert_error(&err, "s.obj", Some(7), &["non-planar face", "limit"]);
}

#[test]
fn non_convex_ngon() {
    let obj = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\n\
               f 1 2 3 4 5 6\n";
    let err = obj_error("l_shape", obj);
    assert_error(
        &err,
        "s.obj",
        Some(9),
        &["non-convex face with 6 corners", "corner 4"],
    );
}

#[test]
fn missing_mtl_file() {
    let obj = "# scene\nmtllib nowhere.mtl\nv 0 0 0\n";
    let path = write("missing_mtl", &[("s.obj", obj.as_bytes())]);
    let err = load(&path).unwrap_err().to_string();
    assert_error(
        &err,
        "s.obj",
        Some(2),
        &["cannot read material library 'nowhere.mtl'"],
    );
}

#[test]
fn missing_material() {
    let obj = GOOD.replace("usemtl lamp", "usemtl lapm");
    let err = obj_error("missing_material", &obj);
    assert_error(
        &err,
        "s.obj",
        Some(line_of(&obj, "usemtl lapm")),
        &["usemtl 'lapm': no such material", "s.mtl"],
    );
    let obj = "v 0 0 0\nusemtl lamp\n";
    let err = obj_error("no_mtllib", obj);
    assert_error(&err, "s.obj", Some(2), &["no mtllib"]);
}

#[test]
fn face_without_material() {
    let obj = "mtllib s.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nusemtl lamp\nf 1 2 3\n";
    let err = obj_error("no_usemtl", obj);
    assert_error(&err, "s.obj", Some(5), &["face has no material"]);
}

#[test]
fn scene_without_faces() {
    let err = obj_error("no_faces", "mtllib s.mtl\nv 0 0 0\nv 1 0 0\n");
    assert_error(&err, "s.obj", None, &["no faces"]);
    let err = obj_error("empty", "");
    assert_error(&err, "s.obj", None, &["no faces"]);
}

#[test]
fn scene_without_emitter() {
    let err = obj_error("no_emitter", &GOOD.replace("lamp", "grey"));
    assert_error(&err, "s.obj", None, &["no emitter"]);
}

// ---- bad MTL input ---------------------------------------------------------------------

#[test]
fn reflectance_outside_unit_interval() {
    for bad in ["1.0", "-0.1", "nan", "1.2"] {
        let mtl = format!("# lib\nnewmtl lamp\nKd 0.5 {bad} 0.5\nKe 1 1 1\n");
        let err = mtl_error("kd_range", &mtl);
        assert_error(&err, "s.mtl", Some(3), &[]);
        assert!(
            err.contains("outside [0, 1)") || err.contains("not finite"),
            "{err}"
        );
    }
}

#[test]
fn negative_or_non_finite_emission() {
    let err = mtl_error("ke_negative", "newmtl lamp\nKd 0.5 0.5 0.5\nKe 1 -1 1\n");
    assert_error(&err, "s.mtl", Some(3), &["emission Ke -1", "negative"]);
    let err = mtl_error("ke_inf", "newmtl lamp\nKd 0.5 0.5 0.5\nKe 1 inf 1\n");
    assert_error(&err, "s.mtl", Some(3), &["not finite"]);
}

#[test]
fn malformed_materials() {
    // tobj panics on this one (fewer than three numbers).
    let err = mtl_error("kd_two", "newmtl lamp\nKd 0.5 0.5\nKe 1 1 1\n");
    assert_error(
        &err,
        "s.mtl",
        Some(2),
        &["`Kd` needs 1 or 3 numbers, found 2"],
    );
    let err = mtl_error(
        "no_kd",
        "newmtl lamp\nKe 1 1 1\nnewmtl grey\nKd 0.5 0.5 0.5\n",
    );
    assert_error(&err, "s.mtl", Some(1), &["material 'lamp' has no `Kd`"]);
    let err = mtl_error("kd_before", "Kd 0.5 0.5 0.5\nnewmtl lamp\n");
    assert_error(&err, "s.mtl", Some(1), &["before any `newmtl`"]);
    let err = mtl_error(
        "duplicate",
        "newmtl lamp\nKd 0.5 0.5 0.5\nKe 1 1 1\nnewmtl lamp\nKd 0.1 0.1 0.1\n",
    );
    assert_error(
        &err,
        "s.mtl",
        Some(4),
        &["'lamp' is already defined at", "s.mtl:1"],
    );
    let err = mtl_error("spectral", "newmtl lamp\nKd spectral wood.rfl\n");
    assert_error(&err, "s.mtl", Some(2), &["not supported"]);
    let path = write(
        "mtl_binary",
        &[
            ("s.obj", GOOD.as_bytes()),
            ("s.mtl", b"newmtl lamp\n\x00\x01"),
        ],
    );
    let err = load(&path).unwrap_err().to_string();
    assert_error(&err, "s.mtl", Some(2), &["binary"]);
}

// ---- bad camera input ------------------------------------------------------------------

fn camera_error(name: &str, camera: &str) -> String {
    let path = write(
        name,
        &[
            ("s.obj", GOOD.as_bytes()),
            ("s.mtl", MTL.as_bytes()),
            ("s.camera", camera.as_bytes()),
        ],
    );
    match load(&path) {
        Ok(_) => panic!("{name}: loaded, expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_camera_files() {
    let good = "eye 0 0 -5\ntarget 0 0 0\nup 0 1 0\nfov_deg 40\n";
    let err = camera_error("cam_number", &good.replace("target 0 0 0", "target 0 x 0"));
    assert_error(&err, "s.camera", Some(2), &["'x' is not a number"]);
    let err = camera_error("cam_keyword", &format!("{good}zoom 2\n"));
    assert_error(
        &err,
        "s.camera",
        Some(5),
        &["unknown camera statement 'zoom'"],
    );
    let err = camera_error("cam_twice", &format!("{good}eye 1 1 1\n"));
    assert_error(&err, "s.camera", Some(5), &["`eye` given twice"]);
    let err = camera_error("cam_missing", &good.replace("fov_deg 40\n", ""));
    assert_error(&err, "s.camera", None, &["missing `fov_deg`"]);
    let err = camera_error("cam_up", &good.replace("up 0 1 0", "up 0 0 2"));
    assert_error(&err, "s.camera", Some(3), &["parallel"]);
    let err = camera_error("cam_fov", &good.replace("fov_deg 40", "fov_deg 180"));
    assert_error(&err, "s.camera", Some(4), &["outside (0, 180)"]);
    let err = camera_error("cam_eye", &good.replace("target 0 0 0", "target 0 0 -5"));
    assert_error(&err, "s.camera", Some(2), &["target equals eye"]);
}

// ---- what loads --------------------------------------------------------------------------

fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn object<'a>(scene: &'a Scene, name: &str) -> Vec<&'a Polygon> {
    let index = scene
        .objects
        .iter()
        .position(|o| o == name)
        .unwrap_or_else(|| panic!("no object '{name}' in {:?}", scene.objects));
    scene
        .polygons
        .iter()
        .filter(|p| p.object == index)
        .collect()
}

/// `sum (c - o) . n A / 3` with `o` on the floor (y = 0): the volume a closed outward shell
/// encloses; faces left out on the floor add nothing, so it stays positive for furniture.
fn signed_volume(polys: &[&Polygon]) -> f64 {
    polys
        .iter()
        .map(|p| {
            p.centre().y * p.normal.y * p.area + {
                let c = p.centre();
                (c.x * p.normal.x + c.z * p.normal.z) * p.area
            }
        })
        .sum::<f64>()
        / 3.0
}

#[test]
fn cornell_box_loads_with_objects_camera_and_orientation() {
    let path = scenes_dir().join("cornell/cornell.obj");
    let scene = load(&path).unwrap();
    assert_eq!(scene.name, "cornell");
    assert_eq!(scene.polygons.len(), 16);
    assert!(scene.polygons.iter().all(|p| p.sides == 4));
    assert_eq!(
        scene.objects,
        [
            "floor",
            "light",
            "ceiling",
            "back_wall",
            "right_wall",
            "left_wall",
            "short_block",
            "tall_block"
        ]
    );
    let cam = scene.camera.expect("cornell.camera");
    assert_eq!(cam.eye, DVec3::new(0.278, 0.273, -0.8));
    assert_eq!((cam.target - cam.eye).normalize(), DVec3::Z);
    assert_eq!(cam.up, DVec3::Y);
    let fov = 2.0 * (0.0125f64 / 0.035).atan().to_degrees();
    assert!(
        (cam.fov_y_deg - fov).abs() < 1e-4,
        "{} vs {fov}",
        cam.fov_y_deg
    );

    // The red wall is the one slightly non-planar face of the data: repaired, with a warning.
    let text = std::fs::read_to_string(&path).unwrap();
    let left_line = text.lines().position(|l| l == "o left_wall").unwrap() + 7;
    for w in &scene.warnings {
        println!("warning: {w}");
    }
    assert_eq!(scene.warnings.len(), 1, "{:?}", scene.warnings);
    assert!(
        scene.warnings[0]
            .message
            .contains(&format!("cornell.obj:{left_line}:")),
        "{:?}",
        scene.warnings
    );
    assert!(scene.warnings[0].message.contains("non-planar"));

    let axis = |name: &str, n: DVec3| {
        for p in object(&scene, name) {
            assert!(
                p.normal.dot(n) > 0.999,
                "{name}: normal {} not along {n}",
                p.normal
            );
        }
    };
    axis("floor", DVec3::Y);
    axis("ceiling", -DVec3::Y);
    axis("light", -DVec3::Y);
    axis("back_wall", -DVec3::Z);
    axis("right_wall", DVec3::X);
    axis("left_wall", -DVec3::X);
    for block in ["short_block", "tall_block"] {
        let faces = object(&scene, block);
        assert_eq!(faces.len(), 5);
        let centre = faces.iter().map(|p| p.centre()).sum::<DVec3>() / 5.0;
        for p in &faces {
            assert!(
                p.normal.dot(p.centre() - centre) > 0.0,
                "{block} face faces inwards"
            );
        }
        assert!(signed_volume(&faces) > 0.0);
    }
    // The light hangs 0.1 mm below the ceiling and is the only emitter.
    let light = object(&scene, "light")[0];
    let ceiling = object(&scene, "ceiling")[0];
    assert!((ceiling.corners[0].y - light.corners[0].y - 1e-4).abs() < 1e-12);
    assert_eq!(scene.polygons.iter().filter(|p| p.is_emitter()).count(), 1);
    assert!((light.area - 0.13 * 0.105).abs() < 1e-12);
    assert!(scene
        .polygons
        .iter()
        .all(|p| p.reflectance.iter().all(|&r| (0.0..1.0).contains(&r))));
}

#[test]
fn slightly_non_planar_quad_is_repaired_with_a_warning() {
    let obj = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 1 0 0\nv 1 1 0.0001\nv 0 1 0\nf 1 2 3 4\n";
    let scene = load_ok("repair", obj);
    assert_eq!(scene.polygons.len(), 1);
    assert_eq!(scene.warnings.len(), 1);
    assert!(
        scene.warnings[0].message.contains("s.obj:7:")
            && scene.warnings[0].message.contains("non-planar")
    );
    let p = &scene.polygons[0];
    for c in &p.corners {
        assert!((*c - p.corners[0]).dot(p.normal).abs() < 1e-15);
    }
}

#[test]
fn non_convex_quad_is_split_with_a_warning() {
    let obj = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 2 0 0\nv 0.5 0.5 0\nv 0 2 0\nf 1 2 3 4\n";
    let scene = load_ok("dart", obj);
    assert_eq!(scene.polygons.len(), 2);
    assert!(scene
        .polygons
        .iter()
        .all(|p| p.sides == 3 && p.normal.z > 0.999));
    let area: f64 = scene.polygons.iter().map(|p| p.area).sum();
    assert!((area - 1.0).abs() < 1e-12, "{area}");
    assert!(
        scene.warnings[0].message.contains("s.obj:7:")
            && scene.warnings[0].message.contains("non-convex quad")
    );
}

#[test]
fn ngons_are_fan_split_into_quads_and_a_triangle() {
    let mut obj = String::from("mtllib s.mtl\nusemtl lamp\n");
    for n in [5, 6, 7] {
        for k in 0..n {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            obj += &format!("v {} {} 0\n", a.cos(), a.sin());
        }
        obj += "f";
        for k in 0..n {
            obj += &format!(" {}", k as i64 - n as i64);
        }
        obj += "\n";
    }
    let scene = load_ok("ngons", &obj);
    let sides: Vec<u8> = scene.polygons.iter().map(|p| p.sides).collect();
    assert_eq!(sides, [4, 3, 4, 4, 4, 4, 3]);
    // The three n-gons lie on top of each other: only the overlap warnings, once per pair of
    // faces (lines 8, 15, 23), none for the pieces of one face.
    let other: Vec<&Warning> = scene
        .warnings
        .iter()
        .filter(|w| w.kind != WarningKind::CoplanarOverlap)
        .collect();
    assert!(other.is_empty(), "{other:?}");
    assert_eq!(scene.warnings.len(), 3, "{:?}", scene.warnings);
    let area: f64 = scene.polygons.iter().map(|p| p.area).sum();
    let want: f64 = [5.0f64, 6.0, 7.0]
        .iter()
        .map(|&n| 0.5 * n * (std::f64::consts::TAU / n).sin())
        .sum();
    assert!((area - want).abs() < 1e-12, "{area} vs {want}");
}

#[test]
fn object_names_are_kept_and_repeats_merge() {
    let obj = "mtllib s.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\
               usemtl grey\nf 1 2 3\no table\nf 1 2 3\ng chair 1\nusemtl lamp\nf 1 3 4\n\
               o table\nf 1/1 2/2/2 3//3\n";
    let scene = load_ok("objects", obj);
    assert_eq!(scene.objects, ["default", "table", "chair 1"]);
    let objects: Vec<usize> = scene.polygons.iter().map(|p| p.object).collect();
    assert_eq!(objects, [0, 1, 2, 1]);
    // usemtl carries across objects.
    assert!(scene.polygons[3].is_emitter() && !scene.polygons[1].is_emitter());
}

#[test]
fn relative_forward_and_weighted_vertices() {
    let obj = "mtllib s.mtl\nusemtl lamp\nf 1 2 3\nv 0 0 0 2\nv 2 0 0 2\nv 0 2 0 2\nf -3 -2 -1\n";
    let scene = load_ok("indices", obj);
    assert_eq!(scene.polygons.len(), 2);
    assert_eq!(scene.polygons[0].corners, scene.polygons[1].corners);
    assert!((scene.polygons[0].area - 0.5).abs() < 1e-15);
    assert!(scene.camera.is_none());
}

// ---- the paper-sized scenes --------------------------------------------------------------

/// Leaves under the default hierarchy: `4^clamp(ceil(log2(sqrt(A) / (diagonal / 128))), 0, 10)`
/// per polygon.
fn default_leaves(scene: &Scene) -> u64 {
    let patch = scene.diagonal() / 128.0;
    scene
        .polygons
        .iter()
        .map(|p| 4u64.pow((p.area.sqrt() / patch).log2().ceil().clamp(0.0, 10.0) as u32))
        .sum()
}

#[test]
fn generated_scenes_have_the_papers_patch_counts() {
    for (name, polygons, min_leaves) in [("room", 400, 47_000u64), ("hall", 3_100, 90_000)] {
        let path = scenes_dir().join(format!("{name}/{name}.obj"));
        let scene = load(&path).unwrap_or_else(|e| panic!("{e}"));
        let leaves = default_leaves(&scene);
        println!(
            "{name}: {} polygons, {} objects, {leaves} leaves at the default patch size",
            scene.polygons.len(),
            scene.objects.len()
        );
        assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
        assert!(scene.camera.is_some());
        let n = scene.polygons.len() as f64;
        assert!(
            (n / polygons as f64 - 1.0).abs() < 0.05,
            "{name}: {n} polygons"
        );
        assert!(
            leaves >= min_leaves && leaves <= 2 * min_leaves,
            "{name}: {leaves} leaves"
        );
        // What is solved: the scene with its elongated quads cut (default --max-aspect 4).
        let settings = miprad::radiosity::solver::SolveSettings::for_scene(&scene);
        let cut = miprad::session::mesh(&scene, &settings);
        let cut_leaves = default_leaves(&cut);
        println!(
            "{name} as solved: {} polygons ({} cut), {cut_leaves} leaves",
            cut.polygons.len(),
            cut.split_polygons
        );
        assert!(
            cut_leaves >= min_leaves && cut_leaves <= 2 * min_leaves,
            "{name} as solved: {cut_leaves} leaves"
        );
        let area = |s: &Scene| s.polygons.iter().map(|p| p.area).sum::<f64>();
        assert!((area(&cut) / area(&scene) - 1.0).abs() < 1e-12);

        // Orientation: lights face down, floor up, shells inwards, furniture outwards.
        for (i, o) in scene.objects.iter().enumerate() {
            let polys: Vec<&Polygon> = scene.polygons.iter().filter(|p| p.object == i).collect();
            let v = signed_volume(&polys);
            match o.as_str() {
                "floor" => assert!(polys.iter().all(|p| p.normal.y > 0.999_999)),
                "ceiling" => assert!(polys.iter().all(|p| p.normal.y < -0.999_999)),
                o if o.starts_with("light") => {
                    assert!(polys
                        .iter()
                        .all(|p| p.normal.y < -0.999_999 && p.is_emitter()))
                }
                "walls" | "red_wall" => {
                    let (lo, hi) = scene.bounds();
                    let mid = 0.5 * (lo + hi);
                    assert!(
                        polys.iter().all(|p| p.normal.dot(mid - p.centre()) > 0.0),
                        "{o}"
                    );
                }
                _ => assert!(v > 0.0, "{name}: {o} faces inwards (volume {v})"),
            }
        }
        if name == "room" {
            let red = object(&scene, "red_wall");
            assert_eq!(red.len(), 1);
            assert!(red[0].reflectance[0] > 2.0 * red[0].reflectance[1]);
        }
    }
}

#[test]
fn coplanar_overlapping_faces_are_reported_with_both_lines() {
    // Faces at lines 13 and 14 overlap in z = 0 and face the same way; the one at line 15
    // shares only an edge with the first; the one at line 16 overlaps it from the other side
    // (a back-to-back pair, which is how two-sided sheets are modelled): no overlap warning for
    // those, and back-to-back ones (the faces are moved apart) for the last with each of the
    // first two, which it overlaps from behind.
    let obj = "mtllib s.mtl\nusemtl lamp\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 0\nv 1.5 0.5 0\nv 1.5 1.5 0\nv 0.5 1.5 0\nv 0 -1 0\nv 1 -1 0\n\
f 1 2 3 4\nf 5 6 7 8\nf 9 10 2 1\nf 4 3 2 1\n";
    let scene = load_ok("overlap", obj);
    let overlaps: Vec<&String> = scene
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::CoplanarOverlap)
        .map(|w| &w.message)
        .collect();
    assert_eq!(overlaps.len(), 1, "{:?}", scene.warnings);
    assert!(
        overlaps[0].contains("s.obj:14:") && overlaps[0].contains("line 13"),
        "{}",
        overlaps[0]
    );
    let sheets: Vec<&String> = scene
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::BackToBack)
        .map(|w| &w.message)
        .collect();
    assert_eq!(sheets.len(), 2, "{:?}", scene.warnings);
    for (w, line) in sheets.iter().zip(["line 13", "line 14"]) {
        assert!(w.contains("s.obj:16:") && w.contains(line), "{w}");
    }
    // The shipped scenes have none.
    for name in ["cornell", "room", "hall"] {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{name}/{name}.obj"));
        let s = load(&path).unwrap();
        assert!(
            !s.warnings
                .iter()
                .any(|w| w.kind == WarningKind::CoplanarOverlap),
            "{name}: {:?}",
            s.warnings
        );
    }
}
