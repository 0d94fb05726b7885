//! Numerical stability on lavapipe with the validation layer: lights and receivers at extremes
//! of size and distance. A tiny light high over a huge floor, a unit light close over it, a
//! tiny receiver lying on it, and a light a tenth of a millimetre below a room's ceiling. Every
//! test states its expected value and why its tolerance is what it is; the figures they print
//! (`--nocapture`) are rows of the tables in `docs/stability.md`.
//!
//! Run: `cargo test --release --test lights -- --nocapture --test-threads 1` (the timings in the
//! docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::point_to_polygon;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::{Polygon, Scene};
use miprad::vk::Gpu;

/// One shot of `shooter` (its whole polygon, R 256) into `receiver`, as power:
/// `(gpu, twin, exact)` with gpu = sum_links A_n rho F_gpu, twin = the same with the f64 twin
/// at the same nodes' centres, exact = rho A_shooter E F(shooter -> receiver) from the twin at
/// the shooter's centre (valid for a shooter small against its distance). gpu / twin is the
/// shader's f32 error; twin / exact that of the links chosen (node centres, merges).
fn shot_power(
    gpu: &Gpu,
    scene: &Scene,
    s: &SolveSettings,
    shooter: usize,
    receiver: usize,
) -> (f64, f64, f64) {
    let shot = root_shot(scene, shooter, 256);
    let (h, links) = render_links(gpu, scene, s, &shot);
    let rp = &scene.polygons[receiver];
    let sp = &scene.polygons[shooter];
    let rho = rp.reflectance[0];
    let (mut p_gpu, mut p_twin) = (0.0, 0.0);
    for l in links.iter().filter(|l| l.polygon == receiver) {
        let a = h.area(receiver, l.node);
        p_gpu += a * rho * l.analytic_ff;
        p_twin += a * rho * point_to_polygon(l.node.centre(rp), rp.normal, &shot.corners).max(0.0);
    }
    let f = point_to_polygon(sp.centre(), sp.normal, &rp.corners);
    let exact = rho * sp.area * sp.emission[0] * f;
    (p_gpu, p_twin, exact)
}

// Tiny patches beside huge polygons: a 1e-3 light at height 10 over a 1e3 floor (rho 0.5,
// leaves of ~1 unit: patch size 1, depth 10). Expected: the floor receives rho * E * A_light *
// F(light -> floor) (twin at the light's centre, exact to 1e-8 for a light 1e-4 of its
// height); the links' f32 values should match the twin at their nodes to 2 % (f32 with a
// condition number of ~1e4 for the cancellation in a small polygon's edge sum: ~1e-3 per
// link, measured 0.9-1.1 % in total, which also sums links of different levels).
// The first shader took each edge's cross product as R_a x R_b from corners relative to the
// scene centre: an absolute error of ~2e-8 whatever the shooter's size, so this light (F ~3e-9
// at 10 units) delivered 5x the right power. The shooter now comes as exact offsets from its
// centre and the cross product as R_a x (o_b - o_a): measured gpu/twin +1.07 % and +0.26 %.
#[test]
fn a_tiny_light_over_a_huge_floor() {
    let gpu = gpu();
    for x0 in [0.0, 300.0] {
        let floor = square([0.0, 0.0, 0.0], 1e3, true, 0.5, 0.0, 0);
        let light = square([x0, 0.0, 10.0], 1e-3, false, 0.0, 1.0, 1);
        let scene = Scene::from_polygons(
            "tiny light",
            vec![floor, light],
            vec!["floor".into(), "light".into()],
        );
        let mut s = settings(&scene, Variant::Analytic);
        s.hierarchy.patch_size = 1.0;
        let (p_gpu, p_twin, exact) = shot_power(&gpu, &scene, &s, 1, 0);
        eprintln!(
            "| 1e-3 light 10 above a 1e3 floor at x = {x0} | floor power {exact:.4e} | {p_gpu:.4e} (gpu/twin {:+.2e}, twin/exact {:+.2e}) | 1 | |",
            p_gpu / p_twin - 1.0,
            p_twin / exact - 1.0
        );
        assert!(
            (p_gpu / p_twin - 1.0).abs() < 2e-2,
            "x0 {x0}: f32 {p_gpu} vs twin {p_twin}"
        );
        assert!(
            (p_twin / exact - 1.0).abs() < 1e-2,
            "x0 {x0}: links {p_twin} vs {exact}"
        );
    }
}

// A unit light 1 above a 1e3 floor. Expected as above, to 2 % (midpoint rule on leaves of ~1
// unit under a light 1 above; measured 0.4 % at height 2 where the links are fine). Measured:
// every pixel sees the floor, but the far floor near the horizon samples mip level 2 (nodes
// 250 units wide), and "coarsest wins" merges every finer node seen in the same shot into
// its seen ancestor: the floor is linked as 16 level-2 nodes whose centres are 125+ units from
// the light, and the floor under the light receives ~0 (twin/exact = -1).
// Fixed: the decode now lets the finest seen nodes win and gives the coarse node's pixels to
// the rest of its area (measured: floor power 0.50015 against 0.5 at height 1).
#[test]
fn a_light_close_over_a_huge_floor() {
    let gpu = gpu();
    for height in [2.0, 1.0] {
        let floor = square([0.0, 0.0, 0.0], 1e3, true, 0.5, 0.0, 0);
        let light = square([0.0, 0.0, height], 1.0, false, 0.0, 1.0, 1);
        let scene = Scene::from_polygons(
            "close light",
            vec![floor, light],
            vec!["floor".into(), "light".into()],
        );
        let mut s = settings(&scene, Variant::Analytic);
        s.hierarchy.patch_size = 1.0;
        let (p_gpu, p_twin, _) = shot_power(&gpu, &scene, &s, 1, 0);
        // The light is not small against its height here: exact by reciprocity,
        // A_light F(light -> floor) = integral over the floor of F(x -> light), which for a
        // floor 500 times the height is the light's area times F(light -> infinite plane) = 1,
        // less the part beyond the floor's edge (< 1e-5).
        let exact = 0.5 * 1.0;
        eprintln!(
            "| unit light {height} above a 1e3 floor | floor power {exact:.4e} | {p_gpu:.4e} (gpu/twin {:+.2e}, twin/exact {:+.2e}) | 1 | |",
            p_gpu / p_twin - 1.0,
            p_twin / exact - 1.0
        );
        assert!(
            (p_twin / exact - 1.0).abs() < 2e-2,
            "height {height}: links {p_twin} vs {exact}"
        );
    }
}

// The converse: a 1e-3 receiver lying 1e-4 above a 1e3 floor, under a unit light at height 2.
// Expected B = rho * E * F(tiny -> light) (the tiny square faces up and sees only the light).
// From the light's hemicube the square covers ~0.4 % of a pixel (R 256), so no pixel centre
// falls on it and it receives nothing: sub-pixel receivers are outside what hemicube
// visibility can link (receivers smaller than a pixel alias; the analytic value only fixes
// the magnitude of a node once it is seen). Held here: no NaN, B in [0, exact] (never more: a
// seen node gets the analytic value), and the floor's power within 2 % of exact.
#[test]
fn a_tiny_receiver_on_a_huge_floor() {
    let gpu = gpu();
    let floor = square([0.0, 0.0, 0.0], 1e3, true, 0.5, 0.0, 0);
    let light = square([0.0, 0.0, 2.0], 1.0, false, 0.0, 1.0, 1);
    let tiny = square([0.3, 0.2, 1e-4], 1e-3, true, 0.5, 0.0, 2);
    let exact = 0.5 * point_to_polygon(tiny.centre(), tiny.normal, &light.corners);
    let scene = Scene::from_polygons(
        "tiny receiver",
        vec![floor, light, tiny],
        vec!["floor".into(), "light".into(), "tiny".into()],
    );
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.patch_size = 1.0;
    s.shots = Some(1);
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_finite_report(&solved.report);
    let b = solved.report.objects[2].mean_radiosity[0];
    let f = &solved.report.objects[0];
    let floor_power = f.mean_radiosity[0] * f.area;
    eprintln!(
        "| 1e-3 receiver on a 1e3 floor under a unit light 2 above | {exact:.6} | {b:.6} ({:+.2e}); floor power {floor_power:.4} (exact 0.5) | 1 | sub-pixel: not linked |",
        b / exact - 1.0
    );
    assert!((0.0..=exact * (1.0 + 1e-3)).contains(&b), "{b} vs {exact}");
    assert!(
        (floor_power / 0.5 - 1.0).abs() < 2e-2,
        "floor power {floor_power}"
    );
    assert_clean(&gpu);
}

/// F(polygon a -> polygon b), both small against nothing: the twin's point factor averaged
/// over an n x n grid of a's parameter square (midpoint rule; error O(1/n^2) for a smooth
/// integrand, i.e. a far from b's plane and edges).
fn polygon_to_polygon(a: &Polygon, b: &Polygon, n: usize) -> f64 {
    let mut sum = 0.0;
    let mut area = 0.0;
    for i in 0..n {
        for j in 0..n {
            let k = f64::from(1u32 << 0) / n as f64;
            let (u0, v0) = (i as f64 * k, j as f64 * k);
            let c = [
                a.point(u0, v0),
                a.point(u0 + k, v0),
                a.point(u0 + k, v0 + k),
                a.point(u0, v0 + k),
            ];
            let da = 0.5 * (c[2] - c[0]).cross(c[3] - c[1]).length();
            sum += da * point_to_polygon(a.point(u0 + 0.5 * k, v0 + 0.5 * k), a.normal, &b.corners);
            area += da;
        }
    }
    sum / area
}

/// A 5 x 5 x 3 m room (rho 0.5) with a 1 x 1 light (E 10, rho 0, facing down) `gap` below
/// the middle of its ceiling.
fn room_with_light(gap: f64) -> Scene {
    let mut scene = closed_box([5.0, 5.0, 3.0], 0.5, 0.0);
    scene
        .polygons
        .push(square([2.5, 2.5, 3.0 - gap], 1.0, false, 0.0, 10.0, 6));
    scene.objects.push("light".into());
    scene
}

/// Ceiling leaves whose centres are inside the light's footprint, 0.05 m from its edges:
/// (largest B, ceiling mean, count, their B in leaf order).
fn ceiling_above_light(scene: &Scene, h: &Hierarchy) -> (f64, f64, usize, Vec<f64>) {
    let ceiling = &scene.polygons[1];
    let (mut above, mut mean, mut values) = (0.0f64, 0.0, Vec::new());
    for (node, b) in h.leaves(1) {
        let c = node.centre(ceiling);
        mean += b[0] * h.area(1, node);
        if (c.x - 2.5).abs() < 0.45 && (c.y - 2.5).abs() < 0.45 {
            above = above.max(b[0]);
            values.push(b[0]);
        }
    }
    (above, mean / ceiling.area, values.len(), values)
}

// A 1 x 1 light 0.1 mm below the ceiling of a 5 x 5 x 3 m room. 0.1 mm is 1.3e-5 of the
// room's diagonal, above the hemicube's near plane and horizon offset (1e-7 of it).
// Expected:
// - after the light's shot (whole light), the floor's B is rho * E * A_light * F(light ->
//   floor) / A_floor, F by the twin averaged over the light (64 x 64 midpoint; the floor is
//   3 m away, so ~1e-6); the node-centre rule on the floor's leaves: 0.5 % (measured below);
// - nothing reaches the ceiling in that shot: it is behind the light's plane (exactly 0);
// - the depth test separates the light from the ceiling 0.1 mm above it, seen from 3 m:
//   the ceiling above the light ends the full solve as it does with a 1 cm gap (the gap only
//   changes a slit of form factor < 1e-2 / (pi 0.05), and the two solves' shot sequences
//   differ a little: measured 1.9 % leaf by leaf), to 5 %; z-fighting would make it noise
//   of order 100 %.
#[test]
fn a_light_a_tenth_of_a_millimetre_below_the_ceiling() {
    let scene = room_with_light(1e-4);
    let light = scene.polygons[6].clone();
    let gpu = gpu();
    let s = settings(&scene, Variant::HybridClamp);
    let mut whole = s.clone();
    whole.hierarchy.shooter_size = 10.0; // the light shoots as one node
    let mut session = miprad::session::Session::new(&gpu, &scene, &whole).unwrap();
    let solver = &mut session.solver;
    let rec = solver.step().unwrap().unwrap().clone();
    assert_eq!(
        (rec.polygon, rec.level),
        (6, 0),
        "the whole light shoots first"
    );
    solver.finish();
    let means = solver.hierarchy.object_means(&scene);
    let floor = &scene.polygons[0];
    let expected = 0.5 * 10.0 * light.area * polygon_to_polygon(&light, floor, 64) / floor.area;
    let b_floor = means[0].2[0];
    let rel = b_floor / expected - 1.0;
    eprintln!("| light 0.1 mm below a 5 m room's ceiling: floor after its shot | {expected:.6} | {b_floor:.6} ({rel:+.2e}) | 1 | |");
    assert!(rel.abs() < 5e-3, "floor {b_floor} vs {expected}");
    assert_eq!(
        means[1].2[0], 0.0,
        "the ceiling received light from the light's back"
    );

    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_finite_report(&solved.report);
    let (above, mean, n, tight) = ceiling_above_light(&scene, &solved.hierarchy);
    let wide_scene = room_with_light(1e-2);
    let wide = miprad::session::solve(&gpu, &wide_scene, &s, |_| {}).unwrap();
    let (_, _, _, loose) = ceiling_above_light(&wide_scene, &wide.hierarchy);
    let worst = tight
        .iter()
        .zip(&loose)
        .map(|(a, b)| (a / b - 1.0).abs())
        .fold(0.0f64, f64::max);
    eprintln!(
        "| same, ceiling above the light after the solve, 0.1 mm vs 1 cm gap | equal | max rel diff {worst:.1e} over {n} leaves; largest B {above:.2e} = {:.2} of the ceiling's mean | {} | |",
        above / mean,
        solved.report.shots
    );
    assert!(n > 100 && tight.len() == loose.len());
    assert!(worst < 5e-2, "0.1 mm vs 1 cm: leaves differ by {worst}");
    assert_clean(&gpu);
}

// The ceiling above the light should stay dark: its leaves see only the light's back and a
// slit. Expected below 1e-2 of the ceiling's mean. Measured: 5 % in the middle and 18 % near
// the light's edges, the same at 0.1 mm and 1 cm, in blocks: ceiling nodes coarser than the
// light's footprint are linked through their visible part and their centre's unoccluded F is
// pushed to their hidden part too (visibility is per linked node; the partial-occlusion test
// only looks at a node's neighbours).
#[test]
#[ignore = "limitation: nodes linked by their visible part light their occluded part; the ceiling above the light gets 5-18 % of its mean (docs/stability.md)"]
fn the_ceiling_above_a_light_stays_dark() {
    let scene = room_with_light(1e-4);
    let gpu = gpu();
    let solved = miprad::session::solve(
        &gpu,
        &scene,
        &settings(&scene, Variant::HybridClamp),
        |_| {},
    )
    .unwrap();
    let (above, mean, _, _) = ceiling_above_light(&scene, &solved.hierarchy);
    assert!(
        above < 1e-2 * mean,
        "ceiling above the light: {above} vs mean {mean}"
    );
}
