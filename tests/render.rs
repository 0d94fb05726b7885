//! The renderer checked independently on lavapipe with the validation layer: pixels against the
//! solution's radiance computed on the CPU from the camera and the hierarchy; EXR and PNG
//! through their readers; clean failures; the `render` command end to end.

mod common;

use common::*;
use glam::DVec3;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::solver::SolveSettings;
use miprad::render::{
    ambient_term, check_output_path, render_image, write_image, Image, RenderSettings,
};
use miprad::scene::{Camera, Polygon, Scene};
use miprad::Error;
use std::path::{Path, PathBuf};

/// A trapezoid floor (z = 0, facing up: not a parallelogram, so the bilinear map is not
/// affine), a wall behind it facing the camera, and a light above the floor facing down, which
/// the camera sees from behind (culled: the floor shows through it).
fn scene() -> Scene {
    let v = |x: f64, y: f64, z: f64| DVec3::new(x, y, z);
    let floor = Polygon::new(
        &[
            v(0.0, 0.0, 0.0),
            v(2.0, 0.0, 0.0),
            v(1.8, 1.5, 0.0),
            v(0.1, 1.6, 0.0),
        ],
        [0.7, 0.5, 0.3],
        [0.0; 3],
        0,
    );
    let wall = Polygon::new(
        &[
            v(0.0, 1.8, 0.0),
            v(2.0, 1.8, 0.0),
            v(2.0, 1.8, 1.0),
            v(0.0, 1.8, 1.0),
        ],
        [0.4, 0.6, 0.5],
        [0.0; 3],
        1,
    );
    let light = Polygon::new(
        &[
            v(0.6, 0.3, 0.8),
            v(0.6, 0.7, 0.8),
            v(1.1, 0.7, 0.8),
            v(1.1, 0.3, 0.8),
        ],
        [0.0; 3],
        [8.0, 6.0, 4.0],
        2,
    );
    assert!(floor.normal.z > 0.99 && wall.normal.y < -0.99 && light.normal.z < -0.99);
    Scene::from_polygons(
        "render-test",
        vec![floor, wall, light],
        vec!["floor".into(), "wall".into(), "light".into()],
    )
}

fn camera() -> Camera {
    Camera {
        eye: DVec3::new(1.1, -1.4, 2.6),
        target: DVec3::new(1.0, 0.9, 0.2),
        up: DVec3::Z,
        fov_y_deg: 55.0,
    }
}

/// The camera model written out again, apart from the library's: right-handed frame, pixel
/// `(x, y)` with row 0 at the top, vertical field of view over the height.
struct Pinhole {
    eye: DVec3,
    right: DVec3,
    up: DVec3,
    forward: DVec3,
    tan_half: f64,
    width: u32,
    height: u32,
}

impl Pinhole {
    fn new(c: &Camera, width: u32, height: u32) -> Pinhole {
        let forward = (c.target - c.eye).normalize();
        let right = forward.cross(c.up).normalize();
        Pinhole {
            eye: c.eye,
            right,
            up: right.cross(forward),
            forward,
            tan_half: (c.fov_y_deg.to_radians() / 2.0).tan(),
            width,
            height,
        }
    }

    fn aspect(&self) -> f64 {
        f64::from(self.width) / f64::from(self.height)
    }

    /// The pixel a point projects into.
    fn pixel_of(&self, p: DVec3) -> Option<(u32, u32)> {
        let d = p - self.eye;
        let z = d.dot(self.forward);
        if z <= 0.0 {
            return None;
        }
        let sx = d.dot(self.right) / (z * self.tan_half * self.aspect());
        let sy = -d.dot(self.up) / (z * self.tan_half);
        let x = ((sx + 1.0) / 2.0 * f64::from(self.width)).floor();
        let y = ((sy + 1.0) / 2.0 * f64::from(self.height)).floor();
        let inside =
            (0.0..f64::from(self.width)).contains(&x) && (0.0..f64::from(self.height)).contains(&y);
        inside.then_some((x as u32, y as u32))
    }

    /// The ray through image position `(x, y)` in pixels (pixel centres at `i + 0.5`).
    fn ray(&self, x: f64, y: f64) -> DVec3 {
        let sx = x / f64::from(self.width) * 2.0 - 1.0;
        let sy = y / f64::from(self.height) * 2.0 - 1.0;
        (self.forward + sx * self.tan_half * self.aspect() * self.right
            - sy * self.tan_half * self.up)
            .normalize()
    }
}

/// The front face the ray from `eye` along `dir` hits first, with its `(u, v)`.
fn hit(scene: &Scene, eye: DVec3, dir: DVec3) -> Option<(usize, f64, f64)> {
    let mut best: Option<(f64, usize, f64, f64)> = None;
    for (i, poly) in scene.polygons.iter().enumerate() {
        let den = dir.dot(poly.normal);
        if den >= 0.0 {
            continue; // back face or edge-on: one-sided surfaces are culled
        }
        let t = (poly.corners[0] - eye).dot(poly.normal) / den;
        if t <= 0.0 || best.is_some_and(|b| b.0 <= t) {
            continue;
        }
        let (u, v) = inverse_bilinear(poly, eye + t * dir);
        if (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v) {
            best = Some((t, i, u, v));
        }
    }
    best.map(|b| (b.1, b.2, b.3))
}

fn solved_scene() -> (miprad::vk::Gpu, Scene, Hierarchy) {
    let gpu = gpu();
    let scene = scene();
    let mut s = SolveSettings::for_scene(&scene);
    s.shots = Some(12);
    s.hierarchy.patch_size = 0.1;
    s.max_res = 128;
    s.min_res = 64;
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).expect("solve");
    // Floor 32 x 32 leaves, wall 16 x 16: the reconstruction varies within every pixel row.
    assert_eq!(
        (solved.hierarchy.depth(0), solved.hierarchy.depth(1)),
        (5, 4)
    );
    (gpu, scene, solved.hierarchy)
}

// Each chosen surface point is projected to its pixel; the ray through that pixel's centre is
// intersected with the scene on the CPU in f64, and the radiance there reconstructed from the
// hierarchy's leaves. Tolerance per pixel: the rasterizer snaps vertices to 2^-bits of a pixel
// (the device's subPixelPrecisionBits: 8 on lavapipe, >= 4 anywhere), which moves the surface
// point a pixel sees by up to half that step, so we allow the largest change of the CPU's
// radiance over one whole step in x and y (twice the snap); plus 1e-5 of the image's peak for
// the f32 arithmetic (positions relative to the scene centre, the shader's closed-form inverse,
// the texel weights). On lavapipe the largest error seen is ~5e-7 of the peak; the tolerance
// is ~1e-4 of it for the smooth reconstruction, and near a leaf edge with flat patches it
// admits either leaf.
#[test]
fn pixels_equal_the_hierarchy_radiance_at_their_surface_points() {
    let (gpu, scene, h) = solved_scene();
    let (w, ht) = (160u32, 120u32);
    let cam = camera();
    let pin = Pinhole::new(&cam, w, ht);
    let snap_px = 0.5f64.powi(gpu.limits().sub_pixel_precision_bits as i32);
    let ambient = ambient_term(&scene, &h);
    assert!(
        ambient.iter().all(|&a| a > 0.0),
        "12 shots leave unshot power: {ambient:?}"
    );
    for (flat, amb) in [(false, None), (true, None), (false, Some(ambient))] {
        let settings = RenderSettings {
            width: w,
            height: ht,
            camera: Some(cam),
            show_patches: flat,
            ambient: amb,
            supersample: 1,
        };
        let img = render_image(&gpu, &scene, &h, &settings).expect("render");
        assert_eq!(
            (img.width, img.height, img.radiance.len()),
            (w, ht, (w * ht) as usize)
        );
        let peak = img
            .radiance
            .iter()
            .flat_map(|p| p.iter())
            .fold(0.0f32, |m, &x| m.max(x)) as f64;
        assert!(peak > 0.0);
        let mut checked = [0usize; 3];
        for p in 0..2 {
            for iu in 0..24 {
                for iv in 0..24 {
                    let (u, v) = ((f64::from(iu) + 0.5) / 24.0, (f64::from(iv) + 0.5) / 24.0);
                    let Some((px, py)) = pin.pixel_of(scene.polygons[p].point(u, v)) else {
                        continue;
                    };
                    let at = |dx: f64, dy: f64| {
                        let dir = pin.ray(f64::from(px) + 0.5 + dx, f64::from(py) + 0.5 + dy);
                        hit(&scene, cam.eye, dir)
                            .map(|(q, u, v)| (q, expected(&scene, &h, q, u, v, flat, amb)))
                    };
                    let Some((q, want)) = at(0.0, 0.0) else {
                        continue;
                    };
                    let mut spread = 0.0f64;
                    let mut same_polygon = true;
                    for (dx, dy) in [(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)] {
                        match at(dx * snap_px, dy * snap_px) {
                            Some((q2, e)) if q2 == q => {
                                for k in 0..3 {
                                    spread = spread.max((e[k] - want[k]).abs());
                                }
                            }
                            _ => same_polygon = false,
                        }
                    }
                    if !same_polygon {
                        continue; // a silhouette pixel: either surface may win
                    }
                    let got = img.pixel(px, py);
                    for k in 0..3 {
                        let tol = spread + 1e-5 * peak;
                        assert!(
                            (f64::from(got[k]) - want[k]).abs() <= tol,
                            "flat {flat} ambient {amb:?}: polygon {q} pixel ({px},{py}) channel {k}: {} vs {} (tol {tol})",
                            got[k],
                            want[k]
                        );
                    }
                    checked[q] += 1;
                }
            }
        }
        // The floor under the light shows through its culled back.
        let (lx, ly) = pin
            .pixel_of(scene.polygons[2].centre())
            .expect("light in view");
        let under = hit(
            &scene,
            cam.eye,
            pin.ray(f64::from(lx) + 0.5, f64::from(ly) + 0.5),
        );
        assert_eq!(under.map(|u| u.0), Some(0));
        assert!(img.pixel(lx, ly)[0] > 0.0);
        // Pixels that see nothing are 0.
        let mut background = 0;
        for x in 0..w {
            if hit(&scene, cam.eye, pin.ray(f64::from(x) + 0.5, 0.5)).is_none() {
                assert_eq!(img.pixel(x, 0), [0.0; 3]);
                background += 1;
            }
        }
        eprintln!(
            "flat {flat} ambient {}: checked {checked:?}, background {background}, peak {peak}",
            amb.is_some()
        );
        assert!(
            checked[0] > 300 && checked[1] > 150 && background > 10,
            "checked {checked:?}, background {background}"
        );
    }
    assert_clean(&gpu);
}

fn srgb(linear: f64) -> f64 {
    if linear <= 0.0031308 {
        12.92 * linear
    } else {
        1.055 * linear.powf(1.0 / 2.4) - 0.055
    }
}

#[test]
fn exr_and_png_round_trip_through_their_readers() {
    let dir = temp_dir("roundtrip");
    let (w, h) = (7u32, 5u32);
    let radiance: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            let t = i as f32 / (w * h) as f32;
            [
                t * 1.7,
                0.001 + t * t,
                if i % 5 == 0 { 0.0 } else { 3.0 - t },
            ]
        })
        .collect();
    let img = Image {
        width: w,
        height: h,
        radiance,
    };

    let exr_path = dir.join("out.exr");
    write_image(&exr_path, &img, 3.0).expect("write exr");
    let read = exr::prelude::read_first_rgba_layer_from_file(
        &exr_path,
        |res, _| vec![[0.0f32; 3]; res.width() * res.height()],
        move |px: &mut Vec<[f32; 3]>, pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * w as usize + pos.x()] = [r, g, b];
        },
    )
    .expect("read exr");
    let layer = &read.layer_data;
    assert_eq!(
        (layer.size.width(), layer.size.height()),
        (w as usize, h as usize)
    );
    // Lossless f32: bit-exact, and exposure does not apply to EXR.
    assert_eq!(layer.channel_data.pixels, img.radiance);

    let png_path = dir.join("out.png");
    let ev = 1.0;
    write_image(&png_path, &img, ev).expect("write png");
    let decoder = png::Decoder::new(std::fs::File::open(&png_path).expect("png file"));
    let mut reader = decoder.read_info().expect("png header");
    assert!(reader.info().srgb.is_some(), "sRGB chunk");
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).expect("png data");
    assert_eq!((frame.width, frame.height), (w, h));
    assert_eq!(
        (frame.color_type, frame.bit_depth),
        (png::ColorType::Rgb, png::BitDepth::Eight)
    );
    for (i, p) in img.radiance.iter().enumerate() {
        for k in 0..3 {
            // The documented tone map, exactly: sRGB of the clamped exposed value, rounded.
            let want =
                (srgb((f64::from(p[k]) * 2f64.powf(ev)).clamp(0.0, 1.0)) * 255.0).round() as u8;
            assert_eq!(buf[3 * i + k], want, "pixel {i} channel {k} of {p:?}");
        }
    }
    // Only the two images: no temporary left behind.
    assert_eq!(
        files_in(&dir),
        vec!["out.exr".to_string(), "out.png".to_string()]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_output_paths_fail_cleanly_and_leave_no_file() {
    let dir = temp_dir("badpath");
    let img = Image {
        width: 2,
        height: 1,
        radiance: vec![[0.5; 3]; 2],
    };
    let unknown = dir.join("out.jpg");
    let missing_dir = dir.join("no-such-dir").join("out.png");
    for p in [&unknown, &missing_dir, &dir.join("noext"), &dir] {
        assert!(
            matches!(check_output_path(p), Err(Error::Output { .. })),
            "{}",
            p.display()
        );
    }
    assert!(matches!(
        write_image(&unknown, &img, 0.0),
        Err(Error::Output { .. })
    ));
    assert!(write_image(&missing_dir, &img, 0.0).is_err());
    // A short image (fewer pixels than width x height) is refused before writing.
    let short = Image {
        width: 3,
        height: 1,
        radiance: vec![[0.5; 3]; 2],
    };
    assert!(write_image(&dir.join("short.png"), &short, 0.0).is_err());
    assert!(check_output_path(&dir.join("ok.PNG")).is_ok());
    assert_eq!(files_in(&dir), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

fn cornell_or_temp(dir: &Path) -> PathBuf {
    let cornell = PathBuf::from(cornell());
    if cornell.exists() {
        return cornell;
    }
    // A small closed box with a light, in case the Cornell files are absent.
    let obj = "mtllib box.mtl\n\
        v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nv 0 1 0\nv 1 1 0\nv 1 1 1\nv 0 1 1\n\
        v 0.4 0.99 0.4\nv 0.6 0.99 0.4\nv 0.6 0.99 0.6\nv 0.4 0.99 0.6\n\
        o box\nusemtl white\n\
        f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 2 6 7 3\nf 4 3 7 8\nf 1 4 8 5\n\
        o light\nusemtl light\nf 9 10 11 12\n";
    let mtl = "newmtl white\nKd 0.7 0.7 0.7\nnewmtl light\nKd 0 0 0\nKe 10 10 10\n";
    std::fs::write(dir.join("box.obj"), obj).expect("obj");
    std::fs::write(dir.join("box.mtl"), mtl).expect("mtl");
    dir.join("box.obj")
}

#[test]
fn render_command_writes_the_image_and_the_progressive_series() {
    let dir = temp_dir("cli");
    let scene = cornell_or_temp(&dir);
    let out = dir.join("cornell.png");
    let report = dir.join("report.json");
    let (code, stdout, stderr) = Miprad::new()
        .arg("render")
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .args([
            "--shots",
            "4",
            "--every",
            "2",
            "--width",
            "64",
            "--height",
            "48",
            "--validate",
        ])
        .arg("--report")
        .arg(&report)
        .output();
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains(&out.display().to_string()), "{stdout}");
    for p in [
        dir.join("cornell-0001.png"),
        dir.join("cornell-0002.png"),
        out.clone(),
    ] {
        let decoder = png::Decoder::new(
            std::fs::File::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
        );
        let reader = decoder.read_info().expect("png header");
        assert_eq!(
            (reader.info().width, reader.info().height),
            (64, 48),
            "{}",
            p.display()
        );
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("json");
    assert_eq!(json["shots"], 4);
    assert!(
        json["render"]["ambient"].is_array(),
        "the report says the ambient term is on"
    );

    // The plain form, `render SCENE -o OUT` with only the shots, size and validation.
    let plain = dir.join("plain.png");
    let (code, _, stderr) = Miprad::new()
        .arg("render")
        .arg(&scene)
        .arg("-o")
        .arg(&plain)
        .args([
            "--shots",
            "4",
            "--width",
            "64",
            "--height",
            "64",
            "--validate",
        ])
        .output();
    assert_eq!(code, 0, "{stderr}");
    assert!(plain.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_command_refuses_a_bad_output_before_any_work() {
    let dir = temp_dir("cli-bad");
    // The scene does not exist either: the output is checked first.
    for out in [dir.join("x.bmp"), dir.join("missing").join("x.png")] {
        let (code, _, stderr) = Miprad::new()
            .arg("render")
            .arg(dir.join("no-such-scene.obj"))
            .arg("-o")
            .arg(&out)
            .output();
        assert_eq!(code, 1, "{stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("error: output "), "{stderr}");
        assert!(!stderr.contains("no-such-scene"), "{stderr}");
    }
    assert_eq!(files_in(&dir), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- the reference and the difference as images ----

/// Writes `scene` as `dir/STEM.obj` and `.mtl`, one material per polygon, and returns the OBJ.
fn write_obj(scene: &Scene, dir: &Path, stem: &str) -> PathBuf {
    let (mut obj, mut mtl) = (format!("mtllib {stem}.mtl\n"), String::new());
    for (i, p) in scene.polygons.iter().enumerate() {
        let (r, e) = (p.reflectance, p.emission);
        mtl += &format!(
            "newmtl m{i}\nKd {} {} {}\nKe {} {} {}\n",
            r[0], r[1], r[2], e[0], e[1], e[2]
        );
        for c in &p.corners[..p.sides as usize] {
            obj += &format!("v {} {} {}\n", c.x, c.y, c.z);
        }
    }
    let mut v = 1;
    for (i, p) in scene.polygons.iter().enumerate() {
        obj += &format!("o p{i}\nusemtl m{i}\nf");
        for _ in 0..p.sides {
            obj += &format!(" {v}");
            v += 1;
        }
        obj += "\n";
    }
    std::fs::write(dir.join(format!("{stem}.mtl")), mtl).expect("mtl");
    let path = dir.join(format!("{stem}.obj"));
    std::fs::write(&path, obj).expect("obj");
    path
}

/// The pixels of an EXR file, row 0 at the top.
fn read_exr(path: &Path) -> (usize, usize, Vec<[f32; 3]>) {
    let read = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0.0f32; 3]; res.width() * res.height()]),
        |px: &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px.1[pos.y() * px.0 + pos.x()] = [r, g, b];
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let l = read.layer_data;
    (l.size.width(), l.size.height(), l.channel_data.pixels.1)
}

/// The pixels of an 8-bit RGB PNG file.
fn read_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(
        std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    );
    let mut reader = decoder.read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).expect("png data");
    assert_eq!(frame.color_type, png::ColorType::Rgb);
    let px = buf[..frame.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (frame.width, frame.height, px)
}

/// A camera inside the unit-ish box looking into a corner: every pixel sees a wall.
fn inside_camera() -> String {
    "0.5,0.6,0.4, 2,2,1.5, 0,0,1, 100".to_string()
}

// A closed box of uniform reflectance 0.5 and emission 1: the patch-solve reference's radiosity is
// E / (1 - rho) = 2 everywhere (its point factors from inside sum to 1 to 1e-15, its solve
// stops at residual 1e-6), so the linear EXR of `render --reference` is 2 / pi in every pixel
// and channel. A second run loads the cache the first wrote.
#[test]
fn reference_render_of_a_closed_box_is_its_closed_form_radiance() {
    let dir = temp_dir("reference-box");
    let obj = write_obj(&closed_box([1.0, 1.2, 0.8], 0.5, 1.0), &dir, "box");
    let cache = dir.join("cache");
    let out = dir.join("ref.exr");
    for (run, word) in [(0, "computed"), (1, "loaded")] {
        let (code, stdout, stderr) = Miprad::new()
            .arg("render")
            .arg(&obj)
            .arg("--reference")
            .args(["--reference-level", "2", "--reference-rays", "8"])
            .args(["--reference-paths", "0"])
            .arg("--cache")
            .arg(&cache)
            .arg("-o")
            .arg(&out)
            .args(["--width", "48", "--height", "32", "--validate"])
            .args(["--camera", &inside_camera()])
            .output();
        assert_eq!(code, 0, "run {run}: {stderr}");
        assert!(
            stdout.contains("reference: level 2") && stdout.contains(word),
            "run {run}: {stdout}"
        );
    }
    assert_eq!(files_in(&cache).len(), 1, "one cache file");
    let (w, h, px) = read_exr(&out);
    assert_eq!((w, h), (48, 32));
    let want = 2.0 / std::f64::consts::PI;
    let worst = px
        .iter()
        .flatten()
        .map(|&v| (f64::from(v) - want).abs() / want)
        .fold(0.0, f64::max);
    eprintln!("closed box: worst pixel {worst:.2e} off 2/pi");
    assert!(worst < 1e-4, "worst pixel {worst:.2e} off 2/pi");
    let _ = std::fs::remove_dir_all(&dir);
}

// The reference and a converged solve of a wall emitting over a floor (Howell C-14: the
// floor's radiosity falls by a factor of ~20 away from the wall, so a patch placed at the
// wrong (u, v) shows) rendered alike from the same camera agree to a few per cent of the
// peak; the reference transposed would not.
// Supersampling: a render at K x K samples a pixel is, pixel for pixel, the mean of the K x K
// block of the same view rendered K times larger at one sample a pixel (the same
// rasterisation: the larger view's pixel centres are the samples), for smooth and flat
// patches alike; a supersample of 0 or beyond the device's image size is a clear error.
#[test]
fn a_supersampled_render_is_the_box_filtered_larger_render() {
    let gpu = gpu();
    let scene = perpendicular_squares(0.5);
    let solved =
        miprad::session::solve(&gpu, &scene, &SolveSettings::for_scene(&scene), |_| {}).unwrap();
    let camera = Some(Camera {
        eye: DVec3::new(0.5, 2.2, 1.4),
        target: DVec3::new(0.5, 0.4, 0.0),
        up: DVec3::Z,
        fov_y_deg: 50.0,
    });
    for show_patches in [false, true] {
        let (w, h, k) = (40u32, 30u32, 3u32);
        let at = |width, height, supersample| RenderSettings {
            width,
            height,
            camera,
            show_patches,
            ambient: None,
            supersample,
        };
        let small = render_image(&gpu, &scene, &solved.hierarchy, &at(w, h, k)).expect("render");
        let large =
            render_image(&gpu, &scene, &solved.hierarchy, &at(w * k, h * k, 1)).expect("render");
        assert_eq!((small.width, small.height), (w, h));
        let mut worst = 0.0f64;
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let mut sum = 0.0f64;
                    for sy in 0..k {
                        for sx in 0..k {
                            sum += f64::from(large.pixel(x * k + sx, y * k + sy)[c]);
                        }
                    }
                    let mean = sum / f64::from(k * k);
                    let got = f64::from(small.pixel(x, y)[c]);
                    worst = worst.max((got - mean).abs() / mean.abs().max(1e-6));
                }
            }
        }
        assert!(
            worst < 1e-5,
            "show_patches {show_patches}: worst relative {worst}"
        );
        // And it is not the one-sample render: the edges are blended.
        let one = render_image(&gpu, &scene, &solved.hierarchy, &at(w, h, 1)).expect("render");
        let differ = (0..w * h)
            .filter(|&i| one.radiance[i as usize] != small.radiance[i as usize])
            .count();
        assert!(differ > 0, "show_patches {show_patches}");
    }
    for bad in [0, 100_000] {
        let s = RenderSettings {
            width: 8,
            height: 8,
            camera,
            show_patches: false,
            ambient: None,
            supersample: bad,
        };
        let e = render_image(&gpu, &scene, &solved.hierarchy, &s).unwrap_err();
        assert!(e.to_string().contains("supersample"), "{e}");
    }
    assert_clean(&gpu);
}

#[test]
fn reference_render_matches_a_converged_solve_render() {
    let gpu = gpu();
    let scene = perpendicular_squares(0.5);
    let dir = temp_dir("reference-vs-solve");
    let rs = miprad::bench::BenchSettings::default_reference(&scene, true);
    let reference = miprad::reference::solve_cached(&scene, &rs, &dir).expect("reference");
    let ref_h = miprad::difference::reference_hierarchy(&scene, &reference).expect("hierarchy");
    let solved =
        miprad::session::solve(&gpu, &scene, &SolveSettings::for_scene(&scene), |_| {}).unwrap();
    let settings = RenderSettings {
        width: 64,
        height: 48,
        camera: Some(Camera {
            eye: DVec3::new(0.5, 2.2, 1.4),
            target: DVec3::new(0.5, 0.4, 0.0),
            up: DVec3::Z,
            fov_y_deg: 50.0,
        }),
        show_patches: true,
        ambient: None,
        supersample: 1,
    };
    let a = render_image(&gpu, &scene, &ref_h, &settings).expect("render reference");
    let b = render_image(&gpu, &scene, &solved.hierarchy, &settings).expect("render solve");
    let mut t = reference.clone();
    for p in &mut t.radiosity {
        let n = 1usize << reference.level;
        let orig = p.clone();
        for y in 0..n {
            for x in 0..n {
                p[y * n + x] = orig[x * n + y];
            }
        }
    }
    let transposed = miprad::difference::reference_hierarchy(&scene, &t).expect("hierarchy");
    let c = render_image(&gpu, &scene, &transposed, &settings).expect("render transposed");
    assert_clean(&gpu);
    let peak = a.radiance.iter().flatten().fold(0.0f32, |m, &v| m.max(v));
    let mean_diff = |x: &Image, y: &Image| {
        x.radiance
            .iter()
            .flatten()
            .zip(y.radiance.iter().flatten())
            .map(|(p, q)| f64::from((p - q).abs()))
            .sum::<f64>()
            / (x.radiance.len() * 3) as f64
            / f64::from(peak)
    };
    let (solve_diff, transposed_diff) = (mean_diff(&a, &b), mean_diff(&a, &c));
    eprintln!(
        "mean |reference - solve| {solve_diff:.4} of the peak, transposed reference {transposed_diff:.4}"
    );
    assert!(
        solve_diff < 0.004 && transposed_diff > 3.0 * solve_diff,
        "{solve_diff} {transposed_diff}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// The difference of the reference to itself is neutral (white on every lit patch, grey on the
// dark ones, RMS 0), and of the reference scaled by 1.1 (0.9) red (blue) at half strength
// with RMS 0.1 over the lit patches; the wall's part below the emitting floor's plane is dark
// (grey, not counted).
#[test]
fn difference_images_are_neutral_on_the_reference_and_signed_on_a_scaled_one() {
    use miprad::difference::{difference, reference_hierarchy, srgb_decode, DARK_COLOUR};
    let gpu = gpu();
    let scene = wall_crossing_the_horizon();
    let dir = temp_dir("difference");
    let rs = miprad::reference::ReferenceSettings {
        level: 3,
        rays: 8,
        ..Default::default()
    };
    let reference = miprad::reference::solve_cached(&scene, &rs, &dir).expect("reference");
    let settings = RenderSettings {
        width: 64,
        height: 48,
        camera: Some(Camera {
            // From just below the floor's plane: the floor is culled, the whole wall shows.
            eye: DVec3::new(0.5, 2.5, -0.05),
            target: DVec3::new(0.5, 0.0, 0.2),
            up: DVec3::Z,
            fov_y_deg: 60.0,
        }),
        show_patches: true,
        ambient: None,
        supersample: 1,
    };
    let grey = srgb_decode(DARK_COLOUR[0]) as f32;
    for (k, want) in [
        (1.0, [1.0f32, 1.0, 1.0]),
        (1.1, [1.0, 0.5, 0.5]),
        (0.9, [0.5, 0.5, 1.0]),
    ] {
        let mut scaled = reference.clone();
        for v in scaled.radiosity.iter_mut().flatten().flatten() {
            *v *= k;
        }
        let h = reference_hierarchy(&scene, &scaled).expect("hierarchy");
        let (colours, d) = difference(&scene, &reference, &h, 0.2).expect("difference");
        assert!(
            (d.lit.rms_rel_error - (k - 1.0).abs()).abs() < 1e-9,
            "x{k}: RMS {}",
            d.lit.rms_rel_error
        );
        assert!(d.lit.dark_area_fraction > 0.05, "{d:?}");
        let (bright, dark) = if k > 1.0 {
            (1.0, 0.0)
        } else if k < 1.0 {
            (0.0, 1.0)
        } else {
            (0.0, 0.0)
        };
        assert_eq!((d.brighter_fraction, d.darker_fraction), (bright, dark));
        let img = render_image(&gpu, &scene, &colours, &settings).expect("render");
        let want = want.map(|c| srgb_decode(f64::from(c)) as f32);
        let (mut lit, mut grey_px) = (0, 0);
        for p in &img.radiance {
            let near = |c: [f32; 3]| (0..3).all(|i| (p[i] - c[i]).abs() < 1e-5);
            if near(want) {
                lit += 1;
            } else if near([grey; 3]) {
                grey_px += 1;
            } else {
                assert_eq!(
                    *p, [0.0; 3],
                    "x{k}: a pixel neither {want:?}, grey nor background"
                );
            }
        }
        eprintln!("x{k}: {lit} lit pixels, {grey_px} grey");
        assert!(lit > 100 && grey_px > 30, "x{k}: {lit} lit, {grey_px} grey");
    }
    assert_clean(&gpu);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The percentage after `key` in `text` (`... key 12.34 % ...`).
fn percent_after(text: &str, key: &str) -> f64 {
    let at = text
        .find(key)
        .unwrap_or_else(|| panic!("no {key:?} in {text}"))
        + key.len();
    text[at..]
        .split_whitespace()
        .next()
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no number after {key:?} in {text}"))
}

// One shot delivers only the light's direct part, so the solve is darker than the reference on
// the lit patches: the command says so, the image is mostly blue, its bar runs blue to red,
// and the report holds the RMS the command printed.
#[test]
fn render_difference_of_one_shot_is_darker_than_the_reference() {
    let dir = temp_dir("cli-difference");
    let scene = cornell_or_temp(&dir);
    let (out, diff, report, patches) = (
        dir.join("ours.png"),
        dir.join("diff.png"),
        dir.join("r.json"),
        dir.join("patches.csv"),
    );
    let (code, stdout, stderr) = Miprad::new()
        .arg("render")
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .arg("--difference")
        .arg(&diff)
        .args(["--reference-level", "2", "--reference-rays", "8"])
        .arg("--cache")
        .arg(dir.join("cache"))
        .args([
            "--shots",
            "1",
            "--width",
            "64",
            "--height",
            "64",
            "--validate",
        ])
        .arg("--report")
        .arg(&report)
        .arg("--patch-errors")
        .arg(&patches)
        .output();
    assert_eq!(code, 0, "{stderr}");
    let rms = percent_after(&stdout, "RMS relative difference over lit patches");
    let darker = percent_after(&stdout, "darker on");
    assert!(rms > 10.0 && darker > 90.0, "{stdout}");
    // The patch table: one row per reference patch (16 per polygon at level 2), and the lit
    // RMS summed from its rows is the printed one.
    let table = std::fs::read_to_string(&patches).expect("patch table");
    let mut lines = table.lines();
    assert_eq!(lines.next(), Some(miprad::difference::PATCH_TABLE_HEADER));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let polygons = 1 + rows
        .iter()
        .map(|r| r[0].parse::<usize>().expect("polygon"))
        .max()
        .expect("rows");
    for p in 0..polygons {
        let n = rows.iter().filter(|r| r[0] == p.to_string()).count();
        assert_eq!(n, 16, "polygon {p}");
    }
    let (mut area, mut sq) = (0.0, 0.0);
    for r in &rows {
        assert_eq!(r.len(), 14, "{r:?}");
        if r[9] == "1" {
            let (a, e): (f64, f64) = (r[8].parse().expect("area"), r[12].parse().expect("error"));
            area += a;
            sq += a * e * e;
        }
    }
    assert_eq!(
        format!("{:.2}", 100.0 * (sq / area).sqrt()),
        format!("{rms:.2}")
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("json");
    let d = &json["difference"];
    assert_eq!(
        format!(
            "{:.2}",
            100.0 * d["lit"]["rms_rel_error"].as_f64().expect("rms")
        ),
        format!("{rms:.2}")
    );
    assert_eq!(d["full_scale"], 0.2);
    let (w, h, px) = read_png(&diff);
    // 64 rows of image and 4 of colour bar.
    assert_eq!((w, h), (64, 68));
    let image = &px[..64 * 64];
    let blue = image.iter().filter(|p| p[2] > p[0]).count();
    let red = image.iter().filter(|p| p[0] > p[2]).count();
    assert!(blue > 10 * red.max(1), "blue {blue}, red {red}");
    let bar = &px[64 * 66..64 * 67];
    assert!(bar[0][2] == 255 && bar[0][0] < 10, "{:?}", bar[0]);
    assert!(bar[63][0] == 255 && bar[63][2] < 10, "{:?}", bar[63]);
    assert!(
        bar[31].iter().chain(&bar[32]).all(|&c| c > 240),
        "{:?}",
        &bar[31..33]
    );
    assert!(out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

// Bad combinations, values and paths: one `error:` line, exit 1, and nothing written (the
// scene does not exist where the failure is the command line's or the path's).
#[test]
fn render_reference_and_difference_refuse_bad_command_lines_cleanly() {
    let dir = temp_dir("cli-reference-bad");
    let cornell = cornell();
    let missing = dir.join("no-such-scene.obj").display().to_string();
    let out = dir.join("o.png").display().to_string();
    let d = dir.join("d.png").display().to_string();
    let bad_dir = dir.join("missing").join("d.png").display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![&missing, "-o", &out, "--reference", "--difference", &d],
            "cannot be used with",
        ),
        (
            vec![&missing, "-o", &out, "--reference", "--shots", "3"],
            "cannot be used with",
        ),
        (
            vec![&missing, "-o", &out, "--reference", "--every", "2"],
            "cannot be used with",
        ),
        (
            vec![&missing, "-o", &out, "--reference-level", "2"],
            "--reference|--difference",
        ),
        (
            vec![&missing, "-o", &out, "--cache", "c"],
            "--reference|--difference",
        ),
        (
            vec![&missing, "-o", &out, "--difference-scale", "0.1"],
            "--difference",
        ),
        (
            vec![&missing, "-o", &out, "--difference", &bad_dir],
            "output ",
        ),
        (
            vec![&missing, "-o", &out, "--difference", "x.jpg"],
            "unknown image format",
        ),
        (
            vec![&missing, "-o", &out, "--difference", &out],
            "also the output",
        ),
        (
            vec![
                &missing,
                "-o",
                &out,
                "--difference",
                &d,
                "--difference-scale",
                "0",
            ],
            "invalid setting --difference-scale",
        ),
        (
            vec![
                &cornell,
                "-o",
                &out,
                "--reference",
                "--reference-level",
                "13",
            ],
            "invalid setting --reference-level",
        ),
        (
            vec![&cornell, "-o", &out, "--reference", "--reference-rays", "1"],
            "invalid setting --reference-rays",
        ),
    ];
    for (args, want) in cases {
        let (code, _, stderr) = Miprad::new().arg("render").args(&args).output();
        assert_eq!(code, 1, "{args:?}: {stderr}");
        let lines: Vec<&str> = stderr
            .lines()
            .filter(|l| !l.starts_with("warning:"))
            .collect();
        assert_eq!(lines.len(), 1, "{args:?}: {stderr}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(want),
            "{args:?}: {stderr}"
        );
        assert_eq!(files_in(&dir), Vec::<String>::new(), "{args:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// The per-object means `render --difference` prints: the reference against itself is exact
// on every object, and a reference one object of which is 10 % brighter puts that object, and
// only it, at 1 / 1.1 - 1.
#[test]
fn object_means_against_the_reference_are_exact_on_the_reference_itself() {
    let scene = perpendicular_squares(0.5);
    let dir = temp_dir("object-means");
    let rs = miprad::bench::BenchSettings::default_reference(&scene, true);
    let reference = miprad::reference::solve_cached(&scene, &rs, &dir).expect("reference");
    let ref_h = miprad::difference::reference_hierarchy(&scene, &reference).expect("hierarchy");
    let same = miprad::difference::object_means(&scene, &reference, &ref_h).expect("means");
    assert!(!same.is_empty());
    for o in &same {
        assert!(o.relative().abs() < 1e-12, "{}: {}", o.name, o.relative());
    }
    let lit = same
        .iter()
        .position(|o| o.reference.iter().sum::<f64>() > 0.0)
        .expect("a lit object");
    let mut brighter = reference.clone();
    for (p, poly) in scene.polygons.iter().enumerate() {
        if scene.objects[poly.object] == same[lit].name {
            for b in &mut brighter.radiosity[p] {
                *b = b.map(|v| 1.1 * v);
            }
        }
    }
    let means = miprad::difference::object_means(&scene, &brighter, &ref_h).expect("means");
    for (k, o) in means.iter().enumerate() {
        let want = if k == lit { 1.0 / 1.1 - 1.0 } else { 0.0 };
        assert!(
            (o.relative() - want).abs() < 1e-12,
            "{}: {} vs {want}",
            o.name,
            o.relative()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// `render --path-traced` inside a closed box of uniform emission: every pixel near
// E / (1 - rho) / pi. A solve's image compared with it (`--compare`) is within a few per cent
// per block, and a size that does not match fails before anything is solved or written.
#[test]
fn a_path_traced_image_compares_with_a_solve_s() {
    let dir = temp_dir("path-traced");
    let obj = write_obj(&closed_box([1.0, 1.2, 0.8], 0.5, 1.0), &dir, "box");
    let traced = dir.join("traced.exr");
    let size = ["--width", "48", "--height", "32"];
    let (code, stdout, stderr) = Miprad::new()
        .arg("render")
        .arg(&obj)
        .arg("--path-traced")
        .arg("64")
        .arg("-o")
        .arg(&traced)
        .args(size)
        .args(["--camera", &inside_camera()])
        .output();
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("path-traced, 64 paths per pixel"),
        "{stdout}"
    );
    let (w, h, px) = read_exr(&traced);
    assert_eq!((w, h), (48, 32));
    let want = 2.0 / std::f64::consts::PI;
    let mean = px.iter().map(|p| f64::from(p[0])).sum::<f64>() / px.len() as f64;
    assert!(
        (mean / want - 1.0).abs() < 0.02,
        "mean {mean} against {want}"
    );

    let ours = dir.join("ours.exr");
    let map = dir.join("map.png");
    let (code, stdout, stderr) = Miprad::new()
        .arg("render")
        .arg(&obj)
        .arg("-o")
        .arg(&ours)
        .args(size)
        .args(["--camera", &inside_camera(), "--validate", "--compare"])
        .arg(&traced)
        .arg("--compare-map")
        .arg(&map)
        .output();
    assert_eq!(code, 0, "{stderr}");
    // The block map: the image's size and a colour bar of max(4, 32 / 16) rows below.
    let reader = png::Decoder::new(std::fs::File::open(&map).expect("the block map"))
        .read_info()
        .expect("png header");
    assert_eq!((reader.info().width, reader.info().height), (48, 36));
    let line = stdout
        .lines()
        .find(|l| l.starts_with("compared with"))
        .unwrap_or_else(|| panic!("no comparison: {stdout}"));
    // 6 x 4 blocks of 8 x 8; none holds a light (the whole box emits alike), though a noisy
    // pixel of the path tracer may leave one out.
    let blocks: usize = line
        .split(" over ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no block count in {line}"));
    assert!((22..=24).contains(&blocks), "{line}");
    let rms: f64 = line
        .split("luminance ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no RMS in {line}"));
    assert!(rms < 5.0, "{line}");

    let other = dir.join("other.exr");
    let (code, _, stderr) = Miprad::new()
        .arg("render")
        .arg(&obj)
        .arg("-o")
        .arg(&other)
        .args(["--width", "40", "--height", "32", "--compare"])
        .arg(&traced)
        .output();
    assert_eq!(code, 1);
    assert!(
        stderr.contains("but the image to write is 40x32"),
        "{stderr}"
    );
    assert!(!other.exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
