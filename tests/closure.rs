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
    let (err, solved, _) = solve_checked_full(scene, s, rho, Limits::EXACT);
    (err, solved.report.shots, solved.report)
}

/// What [`solve_checked_full`] allows a shot: the power escaping the box, over what it sent,
/// and the hierarchy's uptake off `rho * received`, over `max(sent, 1)`.
#[derive(Clone, Copy, Debug, Default)]
struct Limits {
    escape: f64,
    uptake: f64,
}

impl Limits {
    /// Nothing escapes and the uptake is the record's, to round-off.
    const EXACT: Limits = Limits {
        escape: 1e-9,
        uptake: 1e-9,
    };
}

/// As [`solve_checked`] within `limits`; returns the largest face error, the whole solve and
/// the largest values of the two measures `limits` bounds.
fn solve_checked_full(
    scene: &Scene,
    s: &SolveSettings,
    rho: f64,
    limits: Limits,
) -> (f64, miprad::session::Solved, Limits) {
    let gpu = gpu();
    let mut session = Session::new(&gpu, scene, s).unwrap();
    let mut before = session.solver.hierarchy.total_power_exact()[0];
    let mut worst = Limits::default();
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
        let escape = r.escaped[0].abs() / sent;
        worst.escape = worst.escape.max(escape);
        assert!(
            escape <= limits.escape,
            "shot {}: escaped {} of {sent} (polygon {}, level {}, res {})",
            r.index,
            r.escaped[0],
            r.polygon,
            r.level,
            r.res
        );
        let after = session.solver.hierarchy.total_power_exact()[0];
        let took = after - before;
        let uptake = (took - rho * r.received[0]).abs() / sent.max(1.0);
        worst.uptake = worst.uptake.max(uptake);
        assert!(
            uptake <= limits.uptake,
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
    (err, solved, worst)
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

/// The stiff tests' box with a closed block hanging 2 cm above its floor (0.3 x 0.3 x 0.4),
/// every face of reflectance `rho` emitting 1: still `B = E / (1 - rho)` on every face, since
/// every point sees only such faces (a block standing on the floor would hide part of it, whose
/// emission its one-sided faces' backs absorb).
fn box_with_block(rho: f64) -> Scene {
    let room = stiff(rho);
    let (x0, x1, y0, y1, z0, z1) = (0.4, 0.7, 0.5, 0.8, 0.02, 0.42);
    let faces = [
        [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], // top, +z
        [[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]], // bottom, -z
        [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]], // -y
        [[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]], // +y
        [[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]], // -x
        [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]], // +x
    ];
    let mut polygons = room.polygons.clone();
    polygons.extend(faces.iter().map(|f| quad(*f, rho, 1.0, 6)));
    let mut names = room.objects.clone();
    names.push("block".into());
    let scene = Scene::from_polygons("box with a block", polygons, names);
    // The block's faces face out of it (the fixture's own check).
    let centre = [0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)];
    for p in &scene.polygons[6..] {
        let mid = (p.corners[0] + p.corners[2]) * 0.5;
        let out = mid - glam::DVec3::from_array(centre);
        assert!(p.normal.dot(out) > 0.0, "a block face faces in");
    }
    scene
}

// The error control at its defaults inside a closed box with a block (rho 0.5, exact B = 2):
// the gap under the block makes near shooters (shot below the shooter size; strong shooters
// off here, so that every such shot is a near one) and the strong shots refine their links.
// At every shot `sent = received + escaped` to 1e-9 (`solve_checked_full`); every face comes
// out within TOLERANCE of E / (1 - rho) (measured 0.29 %: the stop's estimate of 0.4 % bounds
// the unshot power; the rest is the form factors' lack of reciprocity, which moves power
// between faces but not out of the box); a second solve gives the same radiosity leaf for
// leaf. Unlike the empty boxes above, power does escape here, and the uptake is the record's
// only to 1.6e-7: 167 of 768 shots lose some, at most 2.8 % of one shot's and 5.6e-6 of all
// that was sent, from pixels along the block's edges that its back faces win (written as
// "nothing") and from the closure's cap (no receiver takes more than a whole hemisphere).
// Found by this test and not yet fixed (docs/stability.md, findings); the limits below are
// those measures with a margin of about 2, so that a change that makes either worse fails
// here.
#[test]
fn near_shooters_and_refined_links_keep_closure_and_repeat_exactly() {
    const TOLERANCE: f64 = 0.005;
    const LIMITS: Limits = Limits {
        escape: 0.05,
        uptake: 1e-6,
    };
    const LEAK: f64 = 2e-5;
    let rho = 0.5;
    let scene = box_with_block(rho);
    let mut s = SolveSettings::for_scene(&scene);
    s.hierarchy.strong_fraction = 0.0;
    let (err, first, worst) = solve_checked_full(&scene, &s, rho, LIMITS);
    let gpu = gpu();
    let again = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_clean(&gpu);
    let (h, size) = (&first.hierarchy, s.hierarchy.shooter_size);
    let history = &first.report.history;
    let near = history
        .iter()
        .filter(|r| h.area(r.polygon, NodeId::ROOT).sqrt() / f64::from(1u32 << r.level) < size)
        .count();
    let refined: usize = history.iter().map(|r| r.decode.refined).sum();
    let leaked = history
        .iter()
        .filter(|r| r.escaped[0] > 1e-9 * r.sent[0])
        .count();
    let leak: f64 = history.iter().map(|r| r.escaped[0]).sum::<f64>()
        / history.iter().map(|r| r.sent[0]).sum::<f64>();
    let shots = first.report.shots;
    eprintln!(
        "| box with a block, defaults | {shots} shots, {near} below the shooter size, {refined} \
         links refined, {leaked} with power escaping (at most {:.1e} of a shot's, \
         {leak:.1e} of all sent; uptake off by at most {:.1e}) | worst face {err:.3e} |",
        worst.escape, worst.uptake
    );
    assert!(
        near > 0,
        "no shot below the shooter size: the near rule did not act"
    );
    assert!(refined > 0, "no link refined");
    assert!(
        err <= TOLERANCE,
        "a face {:.2} % off E / (1 - rho)",
        100.0 * err
    );
    assert!(leak <= LEAK, "{leak:.1e} of the sent power escaped");
    assert_eq!(again.report.shots, shots);
    for p in 0..scene.polygons.len() {
        let a: Vec<_> = first.hierarchy.leaves(p).collect();
        let b: Vec<_> = again.hierarchy.leaves(p).collect();
        assert!(a == b, "polygon {p}: the second solve differs");
    }
}
