//! Solve once, render many, on lavapipe with the validation layer: a resumed solve equals an
//! uninterrupted one; `render --solution --camera-path` writes one image per camera, each the
//! bytes a single `render --solution --camera` of it writes; solutions that do not fit are
//! refused with one line and nothing written; `export` writes a glTF whose vertex colours are
//! the solution's reconstruction there, and which the Khronos validator passes where node is
//! installed.

mod common;

use common::*;
use glam::DVec3;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;
use miprad::solution::Solution;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A closed 1 x 0.8 x 0.6 box of reflectance 0.6 lit by its ceiling, at 16 patches per
/// diagonal and hemicubes of 16 to 32: small enough for 2,000 shots in seconds on lavapipe.
fn small_box() -> (Scene, SolveSettings) {
    let mut scene = closed_box([1.0, 0.8, 0.6], 0.6, 0.0);
    scene.polygons[1].emission = [5.0, 4.0, 3.0];
    let mut s = SolveSettings::for_scene(&scene);
    s.hierarchy.patch_size = scene.diagonal() / 16.0;
    s.max_res = 32;
    s.min_res = 16;
    s.until = Some(0.0);
    (scene, s)
}

/// About 500 shots, saved to bytes and read back, resumed to 1,000 in a new session: every
/// leaf's radiosity equals that of 1,000 shots in one session (to round-off; in fact to the
/// bit, as the same shots are taken in the same order from the same state). The split is the
/// first count from 500 whose last shot is weak, so that the next was chosen before it was
/// taken (drawing ahead, the default), and the file keeps that choice for the resumed solve;
/// the same split without drawing ahead.
#[test]
fn resuming_500_shots_to_1000_equals_an_uninterrupted_solve() {
    let (scene, mut s) = small_box();
    let first = first_count_with_a_chosen_shot(&scene, &s, 500);
    for ahead in [true, false] {
        s.draw_ahead = ahead;
        let (_, chosen) = resume_equals_uninterrupted(&scene, s.clone(), first, 1000);
        assert_eq!(chosen, usize::from(ahead));
    }
}

/// The first shot count from `from` (within 32) after which a solve with drawing ahead holds
/// a shot chosen and not taken: one whose last shot was weak.
fn first_count_with_a_chosen_shot(scene: &Scene, s: &SolveSettings, from: usize) -> usize {
    let gpu = gpu();
    let mut s = s.clone();
    s.draw_ahead = true;
    for first in from..from + 32 {
        s.shots = Some(first);
        let mut session = Session::new(&gpu, scene, &s).unwrap();
        session.run(|_| {}).unwrap();
        if !session.solution().solver.chosen.is_empty() {
            return first;
        }
    }
    panic!("no weak shot among shots {from}..{}", from + 32);
}

/// The same with a cut polygon's pieces shot together: a 6 x 1 x 0.6 box whose long faces are
/// cut in six, with shooters of 1.3 (runs of two pieces), its groups rebuilt on resume.
#[test]
fn resuming_a_solve_with_runs_of_pieces_equals_an_uninterrupted_solve() {
    let mut loaded = closed_box([6.0, 1.0, 0.6], 0.6, 0.0);
    loaded.polygons[1].emission = [5.0, 4.0, 3.0];
    let mut s = SolveSettings::for_scene(&loaded);
    s.hierarchy.shooter_size = 1.3;
    s.hierarchy.strong_fraction = 0.0;
    s.max_res = 32;
    s.min_res = 16;
    s.until = Some(0.0);
    let scene = miprad::session::mesh(&loaded, &s);
    assert!(
        scene.polygons.len() > loaded.polygons.len(),
        "the long faces are cut"
    );
    let (history, _) = resume_equals_uninterrupted(&scene, s, 100, 200);
    assert!(
        history.iter().any(|&(_, _, pieces, _, _)| pieces > 1),
        "runs were shot"
    );
}

/// A shot as the resume tests compare it: (polygon, level, pieces, resolution, links).
type ShotKey = (usize, u8, u32, u32, usize);

/// Solves `first` shots, saves them to bytes, reads them back and resumes to `total` in a new
/// session, and checks shot for shot and leaf for leaf against `total` shots in one session.
/// Returns the shots as (polygon, level, pieces, resolution, links), and how many shots the
/// file kept chosen and not taken.
fn resume_equals_uninterrupted(
    scene: &Scene,
    mut s: SolveSettings,
    first: usize,
    total: usize,
) -> (Vec<ShotKey>, usize) {
    let gpu = gpu();
    s.shots = Some(first);
    let mut session = Session::new(&gpu, scene, &s).unwrap();
    session.run(|_| {}).unwrap();
    let bytes = session.solution().to_bytes();
    drop(session);
    let saved = Solution::from_bytes(&bytes).unwrap();
    assert_eq!(saved.shots(), first);

    let mut s_total = saved.settings.clone();
    s_total.shots = Some(total);
    let mut resumed = Session::new(&gpu, scene, &s_total).unwrap();
    resumed.restore(&saved).unwrap();
    resumed.run(|_| {}).unwrap();
    let resumed = resumed.finish().unwrap();
    let whole = miprad::session::solve(&gpu, scene, &s_total, |_| {}).unwrap();
    assert_eq!(resumed.report.shots, total);
    assert_eq!(whole.report.shots, total);
    let shots = |r: &miprad::radiosity::report::Report| {
        r.history
            .iter()
            .map(|h| (h.polygon, h.level, h.pieces, h.res, h.links))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        shots(&resumed.report),
        shots(&whole.report),
        "the same shots"
    );
    let (a, b) = (&resumed.hierarchy, &whole.hierarchy);
    let mut worst = 0.0f64;
    for p in 0..scene.polygons.len() {
        for ((n, x), (_, y)) in a.leaves(p).zip(b.leaves(p)) {
            for k in 0..3 {
                let d = (x[k] - y[k]).abs() / y[k].abs().max(1e-300);
                worst = worst.max(d);
                // 1e-12: round-off of a different summation order, were there any.
                assert!(d <= 1e-12, "polygon {p} leaf {n:?}: {x:?} vs {y:?}");
            }
        }
    }
    println!("resumed vs uninterrupted: largest relative leaf difference {worst:e}");
    assert_clean(&gpu);
    (shots(&whole.report), saved.solver.chosen.len())
}

/// The command line's resume: 6 shots saved, resumed to 12, equal to 12 shots at once; the
/// options that shape the solve are refused with `--resume`.
#[test]
fn solve_resume_continues_through_the_command_line() {
    let dir = temp_dir("resume");
    let (a, b, c) = (dir.join("a.mrad"), dir.join("b.mrad"), dir.join("c.mrad"));
    let scene = cornell();
    let run = |args: &[&str]| {
        let (code, out, err) = miprad(args);
        assert_eq!(code, 0, "{args:?}\n{out}\n{err}");
        out
    };
    run(&[
        "solve",
        &scene,
        "--shots",
        "6",
        "--hemicube",
        "64",
        "--validate",
        "--save",
        &s(&a),
    ]);
    let out = run(&[
        "solve",
        &scene,
        "--resume",
        &s(&a),
        "--shots",
        "12",
        "--validate",
        "--save",
        &s(&b),
    ]);
    assert!(
        out.contains("resuming") && out.contains("after 6 shots"),
        "{out}"
    );
    run(&[
        "solve",
        &scene,
        "--shots",
        "12",
        "--hemicube",
        "64",
        "--validate",
        "--save",
        &s(&c),
    ]);
    let (b, c) = (Solution::read(&b).unwrap(), Solution::read(&c).unwrap());
    assert_eq!((b.shots(), c.shots()), (12, 12));
    let bits = |s: &Solution| {
        s.hierarchy
            .b
            .iter()
            .chain(&s.hierarchy.db)
            .chain(&s.hierarchy.di)
            .map(|v| v.map(f64::to_bits))
            .collect::<Vec<_>>()
    };
    assert!(
        bits(&b) == bits(&c),
        "resumed and uninterrupted states differ"
    );

    let (code, _, err) = miprad(["solve", &scene, "--resume", &s(&a), "--relax"]);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--resume") && err.contains("--relax"), "{err}");
}

/// Writes `scenes/cornell` into `dir`, with `edit` applied to the OBJ and MTL texts.
fn cornell_copy(dir: &Path, edit: impl Fn(&str, String) -> String) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell");
    for name in ["cornell.obj", "cornell.mtl", "cornell.camera"] {
        let text = std::fs::read_to_string(src.join(name)).unwrap();
        std::fs::write(dir.join(name), edit(name, text)).unwrap();
    }
    dir.join("cornell.obj")
}

fn saved_cornell(dir: &Path) -> PathBuf {
    let path = dir.join("cornell.mrad");
    let (code, out, err) = miprad([
        "solve",
        &cornell(),
        "--shots",
        "10",
        "--hemicube",
        "64",
        "--validate",
        "--save",
        &s(&path),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("solution written to"), "{out}");
    path
}

#[test]
fn a_camera_path_writes_one_image_per_camera_each_equal_to_a_single_render() {
    let dir = temp_dir("camera-path");
    let solution = saved_cornell(&dir);
    let path = dir.join("orbit.txt");
    std::fs::write(
        &path,
        "# two keyframes\n0.278,0.273,-0.8, 0.278,0.273,0, 0,1,0, 39.3\n\n\
         0.5,0.35,-0.7, 0.278,0.273,0.2, 0,1,0, 45 # closer, wider\n",
    )
    .unwrap();
    let size = ["--width", "64", "--height", "48"];
    let out_dir = dir.join("frames");
    std::fs::create_dir(&out_dir).unwrap();
    let out = out_dir.join("view.png");
    let render = |extra: &[&str], output: &Path| {
        let mut args = vec![
            "render".to_string(),
            cornell(),
            "--solution".into(),
            s(&solution),
        ];
        args.extend(["--validate", "-o"].map(String::from));
        args.push(s(output));
        args.extend(size.map(String::from));
        args.extend(extra.iter().map(|a| a.to_string()));
        let (code, stdout, err) = miprad(&args);
        assert_eq!(code, 0, "{args:?}\n{stdout}\n{err}");
        stdout
    };
    for (frames, count) in [(None, 2), (Some("5"), 5)] {
        for f in files_in(&out_dir) {
            std::fs::remove_file(out_dir.join(f)).unwrap();
        }
        let mut extra = vec!["--camera-path", path.to_str().unwrap()];
        if let Some(n) = frames {
            extra.extend(["--frames", n]);
        }
        let stdout = render(&extra, &out);
        let expected: Vec<String> = (1..=count).map(|i| format!("view-{i:04}.png")).collect();
        assert_eq!(files_in(&out_dir), expected, "{stdout}");
        // Each image is what `render --camera` of its camera (as printed) writes.
        let cameras: Vec<&str> = stdout
            .lines()
            .filter_map(|l| {
                l.strip_prefix("wrote ")?
                    .split_once(" camera ")
                    .map(|x| x.1)
            })
            .collect();
        assert_eq!(cameras.len(), count, "{stdout}");
        for (i, camera) in cameras.iter().enumerate() {
            let single = dir.join("single.png");
            render(&["--camera", camera], &single);
            let a = std::fs::read(out_dir.join(&expected[i])).unwrap();
            assert!(
                a == std::fs::read(&single).unwrap(),
                "image {} differs from --camera {camera}",
                i + 1
            );
        }
        if frames.is_some() {
            assert_eq!(cameras[0], "0.278,0.273,-0.8,0.278,0.273,0,0,1,0,39.3");
            assert_eq!(cameras[4], "0.5,0.35,-0.7,0.278,0.273,0.2,0,1,0,45");
        }
    }
}

/// Every way a solution can fail to fit: one error line naming what differs, exit 1, and no
/// output file.
#[test]
fn solutions_that_do_not_fit_are_refused_and_nothing_is_written() {
    let dir = temp_dir("refused");
    let solution = saved_cornell(&dir);
    let good = std::fs::read(&solution).unwrap();
    let truncated = dir.join("truncated.mrad");
    std::fs::write(&truncated, &good[..good.len() / 2]).unwrap();
    // The next format version, which this build does not read.
    let next = miprad::solution::VERSION + 1;
    let mut other = good.clone();
    other[8..12].copy_from_slice(&next.to_le_bytes());
    let version = dir.join("version.mrad");
    std::fs::write(&version, other).unwrap();
    let mut flipped = good.clone();
    let mid = good.len() / 3;
    flipped[mid] ^= 1;
    let corrupt = dir.join("corrupt.mrad");
    std::fs::write(&corrupt, flipped).unwrap();
    let text = dir.join("text.mrad");
    std::fs::write(&text, "not a solution\n").unwrap();

    let moved_dir = dir.join("moved");
    std::fs::create_dir(&moved_dir).unwrap();
    // Every vertex 1.001 times further from the origin: the same faces, other geometry.
    let moved = cornell_copy(&moved_dir, |name, t| {
        if name != "cornell.obj" {
            return t;
        }
        t.lines()
            .map(|l| match l.strip_prefix("v ") {
                Some(rest) => {
                    let v: Vec<f64> = rest
                        .split_whitespace()
                        .map(|x| x.parse().unwrap())
                        .collect();
                    format!("v {} {} {}", v[0] * 1.001, v[1] * 1.001, v[2] * 1.001)
                }
                None => l.to_string(),
            })
            .collect::<Vec<_>>()
            .join("\n")
    });
    let repainted_dir = dir.join("repainted");
    std::fs::create_dir(&repainted_dir).unwrap();
    let repainted = cornell_copy(&repainted_dir, |name, t| {
        if name == "cornell.mtl" {
            t.replace("Kd 0.63 0.065 0.05", "Kd 0.6 0.065 0.05")
        } else {
            t
        }
    });
    let cornell = cornell();
    let cases: [(&str, &Path, &str); 6] = [
        (&cornell, &truncated, "truncated in the node radiosity"),
        (
            &cornell,
            &version,
            &format!(
                "format version {next}; this build reads versions {} to {}",
                miprad::solution::OLDEST_READ,
                miprad::solution::VERSION
            ),
        ),
        (&cornell, &corrupt, "corrupt: checksum"),
        (&cornell, &text, "not a miprad solution file"),
        (
            moved.to_str().unwrap(),
            &solution,
            "made for another scene: polygon 0 (object floor): its geometry differs",
        ),
        (
            repainted.to_str().unwrap(),
            &solution,
            "its material differs",
        ),
    ];
    let out = dir.join("out");
    std::fs::create_dir(&out).unwrap();
    for (scene, sol, says) in cases {
        for cmd in ["render", "export"] {
            let target = out.join(if cmd == "render" { "x.png" } else { "x.glb" });
            let (code, stdout, err) =
                miprad([cmd, scene, "--solution", &s(sol), "-o", &s(&target)]);
            assert_eq!(code, 1, "{cmd} {}: {stdout}\n{err}", sol.display());
            let errors: Vec<&str> = err
                .lines()
                .filter(|l| !l.starts_with("warning: "))
                .collect();
            assert_eq!(errors.len(), 1, "{err}");
            assert!(
                errors[0].starts_with("error: solution ") && errors[0].contains(says),
                "{cmd}: {err}"
            );
            assert!(
                files_in(&out).is_empty(),
                "{cmd} wrote {:?}",
                files_in(&out)
            );
        }
    }
    // Resuming refuses them the same way, before any shot.
    let (code, _, err) = miprad(["solve", moved.to_str().unwrap(), "--resume", &s(&solution)]);
    assert_eq!(code, 1);
    assert!(err.contains("its geometry differs"), "{err}");
}

/// A scene with T-junctions: a long floor (cut into pieces) under a wall whose bottom edge
/// gets the pieces' corners as stitches, lit from above. OBJ + MTL text.
fn stitched_scene(dir: &Path) -> PathBuf {
    let obj = "mtllib s.mtl\n\
        v 0 0 0\nv 8 0 0\nv 8 1 0\nv 0 1 0\n\
        v 0 1 0\nv 8 1 0\nv 8 1 3\nv 0 1 3\n\
        v 3.5 0.3 2.5\nv 3.5 0.7 2.5\nv 4.5 0.7 2.5\nv 4.5 0.3 2.5\n\
        v 6 0.2 1\nv 7 0.2 1\nv 6.5 0.2 2\n\
        o floor\nusemtl grey\nf 1 2 3 4\n\
        o wall\nusemtl red\nf 5 6 7 8\n\
        o light\nusemtl light\nf 9 10 11 12\n\
        o fin\nusemtl grey\nf 13 15 14\n";
    let mtl = "newmtl grey\nKd 0.6 0.6 0.6\nnewmtl red\nKd 0.7 0.2 0.1\n\
        newmtl light\nKd 0 0 0\nKe 20 18 15\n";
    std::fs::write(dir.join("s.obj"), obj).unwrap();
    std::fs::write(dir.join("s.mtl"), mtl).unwrap();
    dir.join("s.obj")
}

fn exported(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let scene = stitched_scene(dir);
    let solution = dir.join("s.mrad");
    let glb = dir.join("s.glb");
    let (code, out, err) = miprad([
        "solve",
        &s(&scene),
        "--shots",
        "20",
        "--hemicube",
        "64",
        "--validate",
        "--save",
        &s(&solution),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    let (code, out, err) = miprad([
        "export",
        &s(&scene),
        "--solution",
        &s(&solution),
        "-o",
        &s(&glb),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("4 meshes"), "{out}");
    (scene, solution, glb)
}

/// The solved scene as `export` sees it: cut with the solution's settings, pushed.
fn solved(scene: &Path, solution: &Path) -> (Scene, Hierarchy) {
    let saved = Solution::read(solution).unwrap();
    let raw = Scene::load(scene).unwrap();
    let cut = miprad::session::mesh(&raw, &saved.settings);
    let mut h = saved.restore_hierarchy(&cut).unwrap();
    h.push_pull_all();
    (cut, h)
}

/// Reads the .glb back with the `gltf` crate: per mesh its name, and per triangle its three
/// vertices' positions, COLOR_0 and _RADIANCE.
type Vertex = ([f32; 3], [f32; 3], [f32; 3]);
fn read_glb(path: &Path) -> Vec<(String, Vec<[Vertex; 3]>)> {
    let bytes = std::fs::read(path).unwrap();
    let doc = gltf::Gltf::from_slice(&bytes).expect("a glTF binary");
    let blob = doc.blob.clone().expect("a BIN chunk");
    let mut out = Vec::new();
    for mesh in doc.meshes() {
        let name = mesh.name().unwrap_or_default().to_string();
        let mut tris = Vec::new();
        for prim in mesh.primitives() {
            assert_eq!(prim.mode(), gltf::mesh::Mode::Triangles);
            let reader = prim.reader(|_| Some(&blob[..]));
            let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
            let col: Vec<[f32; 3]> = reader.read_colors(0).unwrap().into_rgb_f32().collect();
            let rad_acc = prim
                .get(&gltf::Semantic::Extras("RADIANCE".into()))
                .expect("a _RADIANCE attribute");
            let rad: Vec<[f32; 3]> =
                gltf::accessor::Iter::<[f32; 3]>::new(rad_acc, |_| Some(&blob[..]))
                    .unwrap()
                    .collect();
            assert_eq!(
                (pos.len(), col.len(), rad.len()),
                (pos.len(), pos.len(), pos.len())
            );
            let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
            for t in idx.chunks(3) {
                let v = |i: u32| (pos[i as usize], col[i as usize], rad[i as usize]);
                tris.push([v(t[0]), v(t[1]), v(t[2])]);
            }
        }
        out.push((name, tris));
    }
    out
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

/// The glTF's meshes are the objects, named; its triangles are the rasteriser's (stitched
/// T-junctions included); every vertex's `_RADIANCE` is the solution's reconstruction at that
/// point of its polygon, computed here on the CPU from the vertex position alone, and its
/// `COLOR_0` that radiance clamped to 1.
#[test]
fn export_writes_the_solutions_radiance_at_every_vertex() {
    let dir = temp_dir("export");
    let (scene_path, solution, glb) = exported(&dir);
    let (scene, h) = solved(&scene_path, &solution);
    assert!(
        scene.polygons.iter().any(|p| !p.stitches.is_empty()),
        "the test scene has T-junctions"
    );
    let meshes = read_glb(&glb);
    let names: Vec<&str> = meshes.iter().map(|m| m.0.as_str()).collect();
    assert_eq!(names, ["floor", "wall", "light", "fin"]);
    let (mut checked, mut worst) = (0, 0.0f64);
    for (object, (name, tris)) in meshes.iter().enumerate() {
        let polys: Vec<usize> = (0..scene.polygons.len())
            .filter(|&p| scene.polygons[p].object == object)
            .collect();
        let drawn: usize = polys
            .iter()
            .map(|&p| scene.polygons[p].triangle_count())
            .sum();
        assert_eq!(tris.len(), drawn, "{name}: triangles");
        for tri in tris {
            // The polygon holding the triangle: the one whose parameter square holds its
            // centroid (an interior point of exactly one polygon).
            let centroid = (d3(tri[0].0) + d3(tri[1].0) + d3(tri[2].0)) / 3.0;
            let p = *polys
                .iter()
                .find(|&&p| {
                    let q = &scene.polygons[p];
                    let (u, v) = inverse_bilinear(q, centroid);
                    q.normal.dot(centroid - q.corners[0]).abs() < 1e-5
                        && (-1e-9..=1.0 + 1e-9).contains(&u)
                        && (-1e-9..=1.0 + 1e-9).contains(&v)
                })
                .unwrap_or_else(|| panic!("{name}: no polygon holds {centroid}"));
            let q = &scene.polygons[p];
            for &(pos, colour, radiance) in tri {
                let x = d3(pos);
                let apex = q.sides == 3 && (x - q.corners[2]).length() < 1e-5;
                let want = if apex {
                    // The documented rule: the mean of the top row of the polygon's leaves.
                    let d = h.depth(p);
                    let n = 1u32 << d;
                    let mut m = [0.0; 3];
                    for i in 0..n {
                        let b = h.radiosity(p, NodeId::new(d, i, n - 1));
                        (0..3).for_each(|k| m[k] += b[k] / PI / f64::from(n));
                    }
                    m
                } else {
                    let (u, v) = inverse_bilinear(q, x);
                    expected(
                        &scene,
                        &h,
                        p,
                        u.clamp(0.0, 1.0),
                        v.clamp(0.0, 1.0),
                        false,
                        None,
                    )
                };
                for k in 0..3 {
                    let got = f64::from(radiance[k]);
                    // f32 storage (6e-8) and positions in f32 moving the point by ~1e-7 of
                    // the scene across a reconstruction that varies by at most a leaf's
                    // difference per leaf width: 1e-5 of the scene's brightest value.
                    let tol = 1e-5 * 20.0 / PI + 1e-6 * want[k].abs();
                    worst = worst.max((got - want[k]).abs());
                    assert!(
                        (got - want[k]).abs() <= tol,
                        "{name} polygon {p} at {x}: {got} vs {}",
                        want[k]
                    );
                    assert_eq!(colour[k], radiance[k].clamp(0.0, 1.0), "{name}: COLOR_0");
                }
                checked += 1;
            }
        }
    }
    println!("{checked} vertex colours checked, largest difference {worst:e}");
    assert!(checked > 40);
}

/// The Khronos glTF validator (npm `gltf-validator`, installed by scripts/setup.sh into
/// target/gltf-validator) finds no errors. Skipped with a note where node is not installed;
/// where node is but the validator is not, it fails and says how to install it.
#[test]
fn export_passes_the_khronos_validator() {
    let node = std::process::Command::new("node").arg("--version").output();
    if !node.is_ok_and(|o| o.status.success()) {
        println!("note: node is not installed; skipping the glTF validator check (bash scripts/setup.sh installs it)");
        return;
    }
    let module = std::env::var_os("MIPRAD_GLTF_VALIDATOR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("target/gltf-validator/node_modules/gltf-validator")
        });
    assert!(
        module.join("package.json").exists(),
        "node is installed but the glTF validator is not at {}: run bash scripts/setup.sh \
         (npm install --prefix target/gltf-validator gltf-validator)",
        module.display()
    );
    let dir = temp_dir("validator");
    let (_, _, glb) = exported(&dir);
    let script = "const v = require(process.argv[1]);\
        const bytes = new Uint8Array(require('fs').readFileSync(process.argv[2]));\
        v.validateBytes(bytes).then(r => { console.log(JSON.stringify(r.issues)); })\
        .catch(e => { console.error(String(e)); process.exit(2); });";
    let out = std::process::Command::new("node")
        .args(["-e", script, &s(&module), &s(&glb)])
        .output()
        .expect("run node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let issues: serde_json::Value =
        serde_json::from_str(stdout.trim()).expect("the validator's JSON");
    println!("glTF validator: {issues}");
    assert_eq!(issues["numErrors"], 0, "{issues:#}");
    assert_eq!(issues["numWarnings"], 0, "{issues:#}");
}
