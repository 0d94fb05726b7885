//! Numerical stability on lavapipe with the validation layer: the error tables. The GPU's `f32`
//! analytic form factor against its `f64` twin on adversarial configurations, the edge angle by
//! acos, atan2 and the paper's table, and the GPU in table mode against its twin. Every test
//! states what it asserts and why; the tables they print (`--nocapture`) are those of
//! `docs/stability.md`.
//!
//! Run: `cargo test --release --test error_tables -- --nocapture --test-threads 1` (the timings
//! in the docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use glam::DVec3;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::{
    closed_form, point_to_polygon, point_to_polygon_table, AcosMode, AcosTable,
};
use miprad::scene::Scene;
use miprad::vk::Gpu;

/// Renders `shooter`'s whole polygon at R 256 and compares every link's GPU F with the twin
/// (`table`: the acos-table twin and the GPU in table mode).
fn twin_errors(gpu: &Gpu, scene: &Scene, shooter: usize, table: bool) -> (ErrStats, ErrStats) {
    let mut s = settings(scene, Variant::Analytic);
    if table {
        s.acos = AcosMode::Table;
    }
    let shot = root_shot(scene, shooter, 256);
    let (_, links) = render_links(gpu, scene, &s, &shot);
    let t = AcosTable::paper();
    // Two relative floors: 1e-3 (the receivers that carry the power) and 1e-9 (where the
    // tiny shooters' receivers are).
    let (mut e3, mut e6) = (ErrStats::default(), ErrStats::default());
    // Fill-ins carry the f64 twin's value already: only the shader's values are compared.
    for l in links.iter().filter(|l| !l.fill_in) {
        let p = &scene.polygons[l.polygon];
        let c = l.node.centre(p);
        let twin = if table {
            point_to_polygon_table(c, p.normal, &shot.corners, &t)
        } else {
            point_to_polygon(c, p.normal, &shot.corners)
        }
        .max(0.0);
        e3.add(l.analytic_ff, twin, 1e-3);
        e6.add(l.analytic_ff, twin, 1e-9);
    }
    (e3, e6)
}

/// The adversarial configurations of the f32-vs-f64 table: (name, scene, shooter).
fn adversarial() -> Vec<(String, Scene, usize)> {
    let mut v: Vec<(String, Scene, usize)> = vec![
        (
            "parallel unit squares (C-11)".into(),
            parallel_squares(0.5),
            0,
        ),
        ("contact edge (C-14)".into(), perpendicular_squares(0.5), 0),
        (
            "closed box, floor shooting (5 contact edges)".into(),
            closed_box([1.0, 2.0, 0.5], 0.5, 1.0),
            0,
        ),
        (
            "grazing: unit wall over a 20 x 1 floor".into(),
            wall_over_long_floor(20.0),
            0,
        ),
        (
            "horizon: wall crossing the floor's plane".into(),
            wall_crossing_the_horizon(),
            0,
        ),
        (
            "10 random quads, many crossing the horizon".into(),
            random_quads(10, &mut xorshift(0x9E3779B97F4A7C15)),
            0,
        ),
        (
            "parallel squares at scale 1e-3".into(),
            scaled_scene(&parallel_squares(0.5), 1e-3),
            0,
        ),
        (
            "parallel squares at scale 1e4".into(),
            scaled_scene(&parallel_squares(0.5), 1e4),
            0,
        ),
    ];
    for (size, x0) in [
        (1.0, 0.0),
        (1.0, 300.0),
        (1e-1, 0.0),
        (1e-2, 0.0),
        (1e-3, 0.0),
    ] {
        let floor = square([0.0, 0.0, 0.0], 1e3, true, 0.5, 0.0, 0);
        let light = square([x0, 0.0, 10.0], size, false, 0.0, 1.0, 1);
        v.push((
            format!("{size:e} light 10 above a 1e3 floor, x = {x0}"),
            Scene::from_polygons("huge", vec![floor, light], vec!["f".into(), "l".into()]),
            1,
        ));
    }
    v
}

// The GPU's f32 analytic form factor against the f64 twin at the same node centres, one shot
// per configuration. Bound asserted everywhere: 1e-5 absolute (as tests/solve.rs: positions
// relative to the scene centre round at ~6e-8 of its size, and F's condition number near
// contact and at grazing is large). The table prints the relative error too, over links with
// F >= 1e-3 and F >= 1e-9: the absolute error has a floor of ~1e-8 (the cancellation in the
// edge sum of a polygon small against its distance), which is what breaks tiny shooters
// (a_tiny_light_over_a_huge_floor). The parallel squares link 10,723 nodes at scale 1e-3 and
// 16,384 at 1 and 1e4: their nodes sit exactly on a mip-level boundary, and any rounding (as
// at scale 1.001 too) tips some to level 6; not a scale effect (1/1024 links 16,384).
#[test]
fn error_table_gpu_f32_against_the_f64_twin() {
    let gpu = gpu();
    eprintln!("| configuration | links | largest F | max abs error | max abs error / largest F | max rel error (F >= 1e-3) | max rel error (F >= 1e-9), at F |");
    eprintln!("| --- | --- | --- | --- | --- | --- | --- |");
    for (name, scene, shooter) in adversarial() {
        let (e3, e6) = twin_errors(&gpu, &scene, shooter, false);
        eprintln!(
            "| {name} | {} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {:.1e} at {:.1e} |",
            e3.n,
            e3.max_exact,
            e3.max_abs,
            e3.max_abs / e3.max_exact,
            e3.max_rel,
            e6.max_rel,
            e6.at
        );
        assert!(e3.n > 0, "{name}: no links");
        assert!(e3.max_abs <= 1e-5, "{name}: {e3:?}");
    }
    assert_clean(&gpu);
}

/// Angle errors of one method over a sweep, split at 1e-3 rad.
#[derive(Default)]
struct AngleErr {
    small: f64,
    large: f64,
}

impl AngleErr {
    fn add(&mut self, theta: f64, measured: f64) {
        let e = (measured - theta).abs();
        if theta < 1e-3 {
            self.small = self.small.max(e);
        } else {
            self.large = self.large.max(e);
        }
    }
}

// The edge angle three ways, on the CPU: acos(d / (|a||b|)) (the textbook form), atan2(|a x
// b|, a . b) (what AcosMode::Exact computes, in f64 in the twin and in f32 in the shader), and
// the paper's 2048-entry table. a = (1, 0, 0), b = 3 (cos t, sin t, 0), t swept
// logarithmically from 1e-7 to 1 rad and linearly up to pi, 20,000 angles; the reference is t
// itself (the rounding of cos t, sin t is ~1e-16). Expected: acos loses half the digits near
// t = 0 (its error ~ sqrt(eps)), atan2 stays at rounding, the table is ~1e-3 rad near |c| = 1
// and 0.07 rad near |c| = 0.09 (see formfactor.rs). Then the form factor with the exact angles
// and with the table, on configurations of known value: Howell's B-3 (under a corner of a
// unit square) and four times it (under the centre of a 2 x 2 square), the limit 0.5 beside
// an edge, and, as an approximation for a square far away, the equal-area disk.
#[test]
fn error_table_acos_table_against_exact_against_atan2() {
    let table = AcosTable::paper();
    let (mut acos64, mut atan64, mut acos32, mut atan32, mut tab) = (
        AngleErr::default(),
        AngleErr::default(),
        AngleErr::default(),
        AngleErr::default(),
        AngleErr::default(),
    );
    let n = 20_000;
    for i in 0..n {
        let t = if i < n / 2 {
            1e-7 * 1e7f64.powf(i as f64 / (n / 2) as f64)
        } else {
            1.0 + (std::f64::consts::PI - 1.0) * (i - n / 2) as f64 / (n / 2) as f64
        };
        let a = DVec3::X;
        let b = 3.0 * DVec3::new(t.cos(), t.sin(), 0.0);
        let (c, d, r) = (a.cross(b).length(), a.dot(b), a.length() * b.length());
        acos64.add(t, (d / r).clamp(-1.0, 1.0).acos());
        atan64.add(t, c.atan2(d));
        let (a32, b32) = (a.as_vec3(), b.as_vec3());
        let (c32, d32, r32) = (
            a32.cross(b32).length(),
            a32.dot(b32),
            a32.length() * b32.length(),
        );
        acos32.add(t, f64::from((d32 / r32).clamp(-1.0, 1.0).acos()));
        atan32.add(t, f64::from(c32.atan2(d32)));
        tab.add(t, table.acos(d / r));
    }
    eprintln!("| edge angle by | max abs error, t < 1e-3 rad | max abs error, t >= 1e-3 rad |");
    eprintln!("| --- | --- | --- |");
    for (name, e) in [
        ("acos(d / |a||b|), f64", &acos64),
        ("atan2(|a x b|, a . b), f64 (the twin)", &atan64),
        ("acos(d / |a||b|), f32", &acos32),
        ("atan2(|a x b|, a . b), f32 (the shader)", &atan32),
        ("paper's table (2048 x 16 bit, |c|^4)", &tab),
    ] {
        eprintln!("| {name} | {:.1e} | {:.1e} |", e.small, e.large);
    }
    assert!(atan64.small < 1e-15 && atan64.large < 1e-15);
    assert!(
        acos64.small > 1e-9,
        "acos keeps digits near 0? {}",
        acos64.small
    );
    assert!(tab.large < 0.08 && tab.large > 3e-3, "{}", tab.large);

    // The form factor with the exact angles and with the table, against those values.
    let unit = |z: f64, s: f64| {
        [
            DVec3::new(-s, -s, z),
            DVec3::new(-s, s, z),
            DVec3::new(s, s, z),
            DVec3::new(s, -s, z),
        ]
    };
    let cases: Vec<(&str, DVec3, DVec3, [DVec3; 4], f64)> = vec![
        (
            "under the centre of a 2 x 2 square at 1",
            DVec3::ZERO,
            DVec3::Z,
            unit(1.0, 1.0),
            0.5541264240,
        ),
        (
            "B-3: under a corner of a unit square at 1",
            DVec3::new(-1.0, -1.0, 0.0),
            DVec3::Z,
            unit(1.0, 0.5).map(|c| c + DVec3::new(-0.5, -0.5, 0.0)),
            0.1385316060,
        ),
        (
            "1e-3 from a unit wall's edge midpoint (limit 0.5)",
            DVec3::new(0.5, 1e-3, 0.0),
            DVec3::Z,
            [
                DVec3::new(0., 0., 0.),
                DVec3::new(0., 0., 1.),
                DVec3::new(1., 0., 1.),
                DVec3::new(1., 0., 0.),
            ],
            f64::NAN,
        ),
        (
            "unit square at 10 (oracle: the equal-area disk)",
            DVec3::ZERO,
            DVec3::Z,
            unit(10.0, 0.5),
            closed_form::element_to_coaxial_disk(0.5641895835, 10.0),
        ),
    ];
    eprintln!("| configuration | oracle | twin (atan2) | table | table rel error |");
    eprintln!("| --- | --- | --- | --- | --- |");
    for (name, x, n, c, oracle) in cases {
        let exact = point_to_polygon(x, n, &c);
        let t = point_to_polygon_table(x, n, &c, &table);
        let shown = if oracle.is_finite() {
            format!("{oracle:.10}")
        } else {
            "(0.5 at the edge)".to_string()
        };
        eprintln!(
            "| {name} | {shown} | {exact:.10} | {t:.10} | {:+.1e} |",
            t / exact - 1.0
        );
        if oracle.is_finite() && !name.contains("disk") {
            assert!((exact - oracle).abs() < 1e-9, "{name}: {exact} vs {oracle}");
        }
        assert!(
            (t / exact - 1.0).abs() < 0.1,
            "{name}: table {t} vs {exact}"
        );
    }
}

// The GPU in AcosMode::Table against the table twin (same table, same interpolation, f32 vs
// f64) and against the exact twin (the table's own error). Bound: 1e-5 absolute against the
// table twin (as for the exact mode; the table lookup adds one f32 interpolation).
#[test]
fn error_table_gpu_acos_table_against_its_twin() {
    let gpu = gpu();
    eprintln!("| configuration (GPU, acos table) | links | vs table twin: max abs / max rel (F >= 1e-3) | vs exact twin: max abs / max rel (F >= 1e-3) |");
    eprintln!("| --- | --- | --- | --- |");
    for (name, scene, shooter) in adversarial().into_iter().take(6) {
        let (t3, _) = twin_errors(&gpu, &scene, shooter, true);
        // The table GPU against the exact twin: the table's own error as the GPU sees it.
        let mut s = settings(&scene, Variant::Analytic);
        s.acos = AcosMode::Table;
        let shot = root_shot(&scene, shooter, 256);
        let (_, links) = render_links(&gpu, &scene, &s, &shot);
        let mut x3 = ErrStats::default();
        for l in links.iter().filter(|l| !l.fill_in) {
            let p = &scene.polygons[l.polygon];
            let twin = point_to_polygon(l.node.centre(p), p.normal, &shot.corners).max(0.0);
            x3.add(l.analytic_ff, twin, 1e-3);
        }
        eprintln!(
            "| {name} | {} | {:.1e} / {:.1e} | {:.1e} / {:.1e} |",
            t3.n, t3.max_abs, t3.max_rel, x3.max_abs, x3.max_rel
        );
        assert!(t3.max_abs <= 1e-5, "{name}: {t3:?}");
    }
    assert_clean(&gpu);
}
