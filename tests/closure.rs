//! Energy closure and convergence with the default settings, on lavapipe with the validation
//! layer: a closed box of uniform reflectance `rho` and emission `E` has the exact answer
//! `B = E / (1 - rho)` on every face (every shot's hemisphere is covered, so all that is sent
//! is received), whatever the hierarchy depth and LOD bias; with closure each shot delivers
//! exactly what it sends, so the answer is exact up to the stop's remaining unshot power.
//!
//! Checked at every shot: `sent = received + escaped` to 1e-9 of what was sent, and the
//! received power is what the hierarchy really took (`sum A B` pending, recomputed exactly,
//! rises by `rho * received`). At the end, every face against `E / (1 - rho)`.
//!
//! Run: `cargo test --release --test closure -- --nocapture` prints each case's row.

mod common;

use common::*;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::{Acceleration, SolveSettings, StopReason};
use miprad::scene::Scene;
use miprad::session::Session;

/// The box of the stiff tests (1 x 1.3 x 0.8), `E = 1`.
fn stiff(rho: f64) -> Scene {
    closed_box([1.0, 1.3, 0.8], rho, 1.0)
}

/// Coarse, fast settings: R 32, the given depth (leaves of about 1.3 / 2^depth) and bias, each
/// face one shooter (the closed box needs no shooter refinement: nothing occludes).
fn coarse(scene: &Scene, depth: u8, lod_bias: f32) -> SolveSettings {
    let mut s = SolveSettings::for_scene(scene);
    s.hierarchy.patch_size = 1.3 / f64::from(1u32 << depth) * 1.0001;
    s.hierarchy.shooter_size = 10.0;
    s.max_res = 32;
    s.min_res = 32;
    s.lod_bias = lod_bias;
    s
}

/// Solves to its stop, checking closure and the hierarchy's uptake at every shot; returns the
/// largest relative face error against `E / (1 - rho)`, the shots and the final report.
fn solve_checked(
    scene: &Scene,
    s: &SolveSettings,
    rho: f64,
) -> (f64, usize, miprad::radiosity::report::Report) {
    let gpu = gpu();
    let mut session = Session::new(&gpu, scene, s).unwrap();
    let mut before = session.solver.hierarchy.total_power_exact()[0];
    while !session.solver.done() {
        let Some(r) = session.step().unwrap() else {
            break;
        };
        let r = r.clone();
        let sent = r.sent[0].abs();
        let off = (r.sent[0] - r.received[0] - r.escaped[0]).abs();
        assert!(
            off <= 1e-9 * sent,
            "shot {}: closure off by {off} of {sent}",
            r.index
        );
        // Inside a closed box nothing escapes.
        assert!(
            r.escaped[0].abs() <= 1e-9 * sent,
            "shot {}: escaped {}",
            r.index,
            r.escaped[0]
        );
        let after = session.solver.hierarchy.total_power_exact()[0];
        let took = after - before;
        assert!(
            (took - rho * r.received[0]).abs() <= 1e-9 * sent.max(1.0),
            "shot {}: the hierarchy took {took}, the record says rho * {}",
            r.index,
            r.received[0]
        );
        before = after;
    }
    let solved = session.finish().unwrap();
    assert_clean(&gpu);
    let exact = 1.0 / (1.0 - rho);
    let err = solved
        .report
        .objects
        .iter()
        .map(|o| (o.mean_radiosity[0] / exact - 1.0).abs())
        .fold(0.0, f64::max);
    (err, solved.report.shots, solved.report)
}

// rho 0.9 and 0.99 at depths 2 and 4 and LOD biases 0, 0.5 and 1.5, to an error estimate of
// 1e-4 (`--tolerance 1e-4`): every face within 0.3 % of E / (1 - rho) (the remaining unshot
// power alone allows 1e-4; what is left is the form factors' lack of reciprocity, which moves
// power between faces but not out of the box: 0.22-0.23 % at depth 2, the node-centre
// quadrature of 4 x 4 nodes). At bias 0 and depth 4 texels are smaller than pixels in places:
// the decode links the nodes that fall between pixel centres, including those along an edge
// where the pixel's centre ray sees the polygon beyond it (measured 0.009-0.011 %; 3.5 % low
// with no gaps linked, 0.79-0.85 % when a gap whose pixel showed another polygon counted as
// hidden).
#[test]
fn closed_boxes_come_out_right_whatever_the_depth_and_the_bias() {
    let mut failures = Vec::new();
    for rho in [0.9, 0.99] {
        for depth in [2u8, 4] {
            for bias in [0.0f32, 0.5, 1.5] {
                let scene = stiff(rho);
                let mut s = coarse(&scene, depth, bias);
                s.tolerance = Some(1e-4);
                let (err, shots, report) = solve_checked(&scene, &s, rho);
                eprintln!(
                    "| rho {rho} | depth {depth} | bias {bias} | {shots} shots | max face error {:.3e} | estimate {:.1e} |",
                    err, report.stop.error_estimate[0]
                );
                assert_eq!(report.stop.reason, Some(StopReason::Converged));
                if err >= 3e-3 {
                    failures.push(format!("rho {rho} depth {depth} bias {bias}: {err}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

// rho 0.999 (1,000 bounces): within 1 % at the default bias.
#[test]
fn a_closed_box_at_rho_0_999_comes_out_within_one_percent() {
    let rho = 0.999;
    let scene = stiff(rho);
    let mut s = coarse(&scene, 3, 0.5);
    s.tolerance = Some(1e-3);
    let (err, shots, report) = solve_checked(&scene, &s, rho);
    eprintln!("| rho 0.999 | depth 3 | {shots} shots | max face error {err:.3e} |");
    assert!(err < 1e-2, "{err}");
    // Auto relaxed it: the measured return fraction is rho, far above the stiff threshold.
    let omega = report.relax_omega.expect("auto reports omega")[0];
    assert!(omega > 1.5, "omega {omega}");
    assert!((report.stop.return_fraction[0] - rho).abs() < 2e-3);
}

// With no flag at all the solve stops at its own estimate, at most 1 %, and the answer is
// within it: the estimate bounds the power still to come, so every face is at most that low.
#[test]
fn with_no_flags_the_error_estimate_holds() {
    let rho = 0.99;
    let scene = stiff(rho);
    let s = coarse(&scene, 3, 0.5);
    assert_eq!(s.accel, Acceleration::Auto);
    let (err, shots, report) = solve_checked(&scene, &s, rho);
    let estimate = report.stop.error_estimate[0];
    eprintln!("| no flags | {shots} shots | face error {err:.3e} | estimate {estimate:.3e} |");
    assert_eq!(report.stop.reason, Some(StopReason::Converged));
    assert!(estimate <= 0.01);
    assert!(
        err <= estimate,
        "face error {err} above the estimate {estimate}"
    );
}

// An open corridor (floor, walls and ceiling of a 20 x 2 x 2.5 tube, open at both ends, lit by
// a strip under the ceiling): most of each shot leaves through the ends or is absorbed, the
// return fraction stays far below the stiff threshold, and auto does not relax.
#[test]
fn auto_does_not_relax_an_open_corridor() {
    let (l, w, h) = (20.0, 2.0, 2.5);
    let mut polys = vec![
        quad(
            [[0., 0., 0.], [l, 0., 0.], [l, w, 0.], [0., w, 0.]],
            0.5,
            0.0,
            0,
        ),
        quad(
            [[0., 0., h], [0., w, h], [l, w, h], [l, 0., h]],
            0.5,
            0.0,
            1,
        ),
        quad(
            [[0., 0., 0.], [0., 0., h], [l, 0., h], [l, 0., 0.]],
            0.5,
            0.0,
            2,
        ),
        quad(
            [[0., w, 0.], [l, w, 0.], [l, w, h], [0., w, h]],
            0.5,
            0.0,
            3,
        ),
    ];
    let z = h - 0.01;
    polys.push(quad(
        [[1.0, 0.9, z], [1.0, 1.1, z], [19.0, 1.1, z], [19.0, 0.9, z]],
        0.0,
        5.0,
        4,
    ));
    let names = ["floor", "ceiling", "left", "right", "strip"];
    let scene = Scene::from_polygons("corridor", polys, names.map(String::from).to_vec());
    let mut s = SolveSettings::for_scene(&scene);
    s.max_res = 64;
    s.min_res = 32;
    s.shots = Some(60);
    let scene = miprad::session::mesh(&scene, &s);
    let gpu = gpu();
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_clean(&gpu);
    let mu = solved.report.stop.return_fraction;
    let omega = solved.report.relax_omega.expect("auto reports omega");
    eprintln!(
        "| corridor | return fraction {:.3} | omega {:?} |",
        mu[0], omega
    );
    assert!(mu.iter().all(|&m| m < 0.85), "{mu:?}");
    assert_eq!(omega, [1.0; 3]);
    assert!(solved.report.stop.max_closure_error < 1e-9);
}

/// Overshooting converges to what plain shooting converges to, in the corners too. The white
/// Cornell box (scenes/white: the Cornell box with every wall white, so its corners pass light
/// back and forth in every channel), the default settings with the default acceleration and
/// with plain shooting, each to unshot 1e-3 counted per leaf: every node of level 3 (8 x 8 to
/// a wall, 7 cm) within `TOLERANCE` of plain shooting's, where plain shooting
/// gives it at least a tenth of the scene's mean and no shadow's edge crosses it. A node whose
/// unshot power was mostly fresh power and debts cancelling used to be shot whole, the net
/// from one point, so that some leaves' fresh power paid other leaves' debts through the wrong
/// transport: the left wall's top front corner came out 14 % darker than with plain shooting
/// (the largest such node; 20 % on the path-traced reference's patches of the ceiling there).
#[test]
fn overshooting_converges_to_plain_shootings_answer_in_the_corners() {
    // Measured: 5.26 % (the tall block's face by the floor; the two solves' shot orders and links
    // differ, so their discretisation errors do too); with the shot whole, 14.0 %.
    const TOLERANCE: f64 = 0.06;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/white/white.obj");
    let loaded = Scene::load(std::path::Path::new(path)).unwrap();
    let mut s = SolveSettings::for_scene(&loaded);
    s.until = Some(1e-3);
    // Near shooters pinned at one size (the default is half a size): the descent stops at a
    // node too weak to split (`min_power_fraction`), and at two sizes that left plain
    // shooting's floor node at the tall block's foot a level coarser than overshooting's,
    // whose extra power took it past the threshold. That node's receivers then differed by
    // 7.4 % (plain -8.9 %, overshooting -2.0 % against the path-traced reference): a
    // difference of shooters, not of the acceleration this test is about.
    s.hierarchy.near_fraction = 1.0;
    let scene = miprad::session::mesh(&loaded, &s);
    let gpu = gpu();
    let auto = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    s.accel = Acceleration::Plain;
    let plain = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_clean(&gpu);
    let (a, b) = (&auto.hierarchy, &plain.hierarchy);
    let sum = |c: [f64; 3]| c[0] + c[1] + c[2];
    let (mut total, mut area) = (0.0, 0.0);
    for p in 0..scene.polygons.len() {
        let root = NodeId::ROOT;
        total += b.area(p, root) * sum(b.radiosity(p, root));
        area += b.area(p, root);
    }
    let mean = total / area;
    let mut worst = (0.0f64, 0, NodeId::ROOT);
    for p in 0..scene.polygons.len() {
        if scene.polygons[p].is_emitter() {
            continue;
        }
        let level = b.depth(p).min(3);
        let shift = b.depth(p) - level;
        let n = 1usize << level;
        // Per node, its leaves' least and greatest radiosity in plain shooting's answer.
        let mut range = vec![(f64::INFINITY, 0.0f64); n * n];
        for (leaf, v) in b.leaves(p) {
            let r = &mut range[(leaf.y >> shift) as usize * n + (leaf.x >> shift) as usize];
            *r = (r.0.min(sum(v)), r.1.max(sum(v)));
        }
        for y in 0..n {
            for x in 0..n {
                let node = NodeId::new(level, x as u32, y as u32);
                let theirs = sum(b.radiosity(p, node));
                let (lo, hi) = range[y * n + x];
                // Dark nodes, and nodes a shadow's or a lamp's edge crosses (their leaves a
                // factor of 2 apart), where two solves' links differ by more than their
                // acceleration: the ceiling's nodes round the light came out 4-7 % apart.
                if theirs < 0.1 * mean || lo < 0.5 * hi {
                    continue;
                }
                let d = (sum(a.radiosity(p, node)) / theirs - 1.0).abs();
                if d > worst.0 {
                    worst = (d, p, node);
                }
            }
        }
    }
    println!(
        "white box, default against plain: worst node {:.2} % (polygon {}, {:?}); shots {} / {}",
        100.0 * worst.0,
        worst.1,
        worst.2,
        auto.report.shots,
        plain.report.shots
    );
    assert!(
        worst.0 <= TOLERANCE,
        "polygon {} node {:?}: {:.1} % off plain shooting",
        worst.1,
        worst.2,
        100.0 * worst.0
    );
}
