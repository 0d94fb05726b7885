//! Numerical stability (issue 6) on lavapipe with the validation layer: stiff closed scenes,
//! extreme geometry and range, polygon and node counts at the ID encoding's limits, and the
//! error tables (GPU `f32` form factor against its `f64` twin, acos table against exact
//! against atan2). Every test states its expected value and why its tolerance is what it is;
//! the figures they print (`--nocapture`) are the tables of `docs/stability.md`.
//!
//! Run: `cargo test --release --test stability -- --nocapture --test-threads 1` (the timings
//! in the docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use glam::DVec3;
use miprad::radiosity::decode::{Decoder, Link, Variant};
use miprad::radiosity::formfactor::{
    closed_form, point_to_polygon, point_to_polygon_table, AcosMode, AcosTable,
};
use miprad::radiosity::hemicube::{Hemicube, Shot};
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::report::Report;
use miprad::radiosity::solver::{SolveSettings, Solver};
use miprad::scene::{Polygon, Scene};
use miprad::vk::hemicube::VkHemicube;
use miprad::vk::Gpu;
use std::time::Instant;

// ---------------------------------------------------------------------------------------------
// Helpers

fn settings(scene: &Scene, variant: Variant) -> SolveSettings {
    let mut s = SolveSettings::for_scene(scene);
    s.variant = variant;
    s
}

fn new_solver<'s>(gpu: &Gpu, scene: &'s Scene, s: &SolveSettings) -> Solver<'s, VkHemicube> {
    let hierarchy = Hierarchy::new(scene, &s.hierarchy).expect("hierarchy");
    let hemicube = miprad::run::hemicube_for(gpu, scene, &hierarchy, s).expect("hemicube");
    Solver::new(scene, hierarchy, hemicube, s.clone()).expect("solver")
}

fn sum3(v: [f64; 3]) -> f64 {
    v[0] + v[1] + v[2]
}

/// Object means (channel 0) by name after a full solve through `run::solve`.
fn solve_means(gpu: &Gpu, scene: &Scene, s: &SolveSettings) -> Vec<(String, [f64; 3])> {
    let solved = miprad::run::solve(gpu, scene, s, |_| {}).expect("solve");
    assert_finite_report(&solved.report);
    solved
        .report
        .objects
        .iter()
        .map(|o| (o.name.clone(), o.mean_radiosity))
        .collect()
}

fn mean_of(means: &[(String, [f64; 3])], name: &str) -> [f64; 3] {
    means
        .iter()
        .find(|m| m.0 == name)
        .unwrap_or_else(|| panic!("no object {name}"))
        .1
}

/// No NaN or Inf in a report's powers, object means and shot records.
fn assert_finite_report(r: &Report) {
    let p = &r.power;
    for v in p.emitted.iter().chain(&p.total).chain(&p.unshot) {
        assert!(v.is_finite(), "report power {p:?}");
    }
    assert!(r.unshot_fraction.is_finite());
    for o in &r.objects {
        assert!(
            o.mean_radiosity.iter().all(|v| v.is_finite()) && o.area.is_finite(),
            "object {}: {:?}",
            o.name,
            o.mean_radiosity
        );
    }
    for h in &r.history {
        assert!(
            h.unshot_fraction.is_finite() && h.power.iter().all(|v| v.is_finite()),
            "shot {}: {h:?}",
            h.index
        );
    }
}

/// The shot a hemicube would render for a whole polygon at resolution `res`.
fn root_shot(scene: &Scene, polygon: usize, res: u32) -> Shot {
    let poly = &scene.polygons[polygon];
    let c = poly.corners;
    Shot {
        polygon,
        node: NodeId::ROOT,
        corners: c,
        centre: 0.25 * (c[0] + c[1] + c[2] + c[3]),
        normal: poly.normal,
        tangent: c[1] - c[0],
        res,
        area: poly.area,
    }
}

/// Renders one shot of `shooter` (its whole polygon) with the analytic variant and returns its
/// links, after checking that every pixel's ID named a node.
fn render_links(
    gpu: &Gpu,
    scene: &Scene,
    s: &SolveSettings,
    shot: &Shot,
) -> (Hierarchy, Vec<Link>) {
    let hierarchy = Hierarchy::new(scene, &s.hierarchy).unwrap();
    let mut hemicube = miprad::run::hemicube_for(gpu, scene, &hierarchy, s).unwrap();
    let mut decoder = Decoder::new(&hierarchy).unwrap();
    decoder.set_acos(s.acos);
    let mut links = Vec::new();
    let readback = hemicube.render(shot).unwrap();
    let stats = decoder.decode(
        &readback,
        shot,
        &hierarchy,
        scene,
        Variant::Analytic,
        &mut links,
    );
    assert_eq!(stats.invalid, 0, "pixels with invalid IDs");
    (hierarchy, links)
}

/// Max absolute and relative error of a set of (measured, exact) pairs; the relative error
/// only over pairs whose exact value is at least `rel_floor` (below it only the absolute
/// error means anything for f32).
#[derive(Clone, Copy, Debug, Default)]
struct ErrStats {
    n: usize,
    max_abs: f64,
    max_rel: f64,
    /// The exact value where `max_rel` occurred.
    at: f64,
    /// The largest exact value seen.
    max_exact: f64,
}

impl ErrStats {
    fn add(&mut self, measured: f64, exact: f64, rel_floor: f64) {
        self.n += 1;
        let e = (measured - exact).abs();
        self.max_abs = self.max_abs.max(e);
        self.max_exact = self.max_exact.max(exact.abs());
        if exact.abs() >= rel_floor && e / exact.abs() > self.max_rel {
            self.max_rel = e / exact.abs();
            self.at = exact;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Stiff closed scenes: B = E / (1 - rho)

/// What one stiff solve measured.
#[derive(Debug)]
struct Stiff {
    shots: usize,
    /// Solver time (the solver's own clock, without this test's per-shot checks).
    solve_s: f64,
    /// Wall time including the checks.
    wall_s: f64,
    unshot: f64,
    means: Vec<f64>,
    /// Relative bounds on every object's B implied by the form factors and the unshot power.
    bound: (f64, f64),
    /// Per-shot form-factor sums `sum_links A_node F / A_shooter`, min and max.
    ff_sum: (f64, f64),
    /// Largest relative deviation of the uncorrected ORACLES identity over all shots.
    identity_dev: f64,
    /// Shots after which unshot power was higher than before.
    rises: usize,
}

/// A closed 1 x 1.3 x 0.8 box of uniform `rho` and `E = 1`, each face one shooter (shooter
/// size above the box) and a receiver subdivided to `depth` (leaves 1.3 / 2^depth or less).
/// The hemicube is fixed at `res`, so a face's shot links the same nodes with the same form
/// factors every time it shoots (checked).
///
/// Two sums of the links' point form factors matter, and they differ:
/// - per receiving face i, `Fbar(i, j) = sum_links A_n F(n -> j) / A_i` summed over the
///   shooters j: every node's centre sees the five other faces cover its hemisphere, so
///   these rows sum to 1 up to the shader's f32 rounding (~1e-7) when every node is seen;
///   they decide the fixed point, B = E / (1 - rho) exactly;
/// - per shot, `s = sum_links A_n F(n -> j) / A_j`, the fraction of the shooter's power that
///   lands: point factors at node centres are not reciprocal, so s is 1 only to the midpoint
///   rule's O(h) error along the contact edges (depth 3: s - 1 in [-4.4e-3, +2.5e-3];
///   depth 4: [-1.3e-3, +6.9e-4]; measured). Unshot power changes by -(1 - rho s) P per
///   shot, so it can only be monotone while rho * s <= 1: at rho = 0.999 that needs depth 4.
///
/// Checked at every shot: finite records; the bookkeeping identity `total_power()` against
/// `total_power_exact()` to 1e-9 relative; conservation: the exact unshot power changes by
/// exactly (received - sent), where received is the exact change of `sum A B` and sent is
/// received / (rho s), to 1e-9 of the power sent; without overshooting (and with
/// rho * max s <= 1, asserted), unshot power never rises, exact and bookkept. At the end:
/// every face's B lies within the bound that the measured `Fbar` and the remaining unshot
/// radiosity imply (see below).
/// Which acceleration a stiff solve uses.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Accel {
    Plain,
    Overshoot,
    Relax,
}

fn stiff_box(
    rho: f64,
    accel: Accel,
    depth: u8,
    res: u32,
    lod_bias: f32,
    max_shots: usize,
) -> Stiff {
    let e = 1.0;
    let scene = closed_box([1.0, 1.3, 0.8], rho, e);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.patch_size = 1.3 / f64::from(1u32 << depth) * 1.0001;
    s.hierarchy.shooter_size = 10.0;
    s.max_res = res;
    s.min_res = res;
    s.lod_bias = lod_bias;
    s.until = Some(1e-3);
    s.overshoot = accel == Accel::Overshoot;
    s.relax = accel == Accel::Relax;
    let gpu = gpu();
    let mut solver = new_solver(&gpu, &scene, &s);
    let n = scene.polygons.len();
    assert!((0..n).all(|p| solver.hierarchy.depth(p) == depth));
    let area: Vec<f64> = scene.polygons.iter().map(|p| p.area).collect();
    // fbar[j][i]: Fbar(i, j) of shooter j's shot, once seen.
    let mut fbar: Vec<Option<Vec<f64>>> = vec![None; n];
    let exact_u = |h: &Hierarchy| sum3(h.unshot_power_exact());
    let exact_t = |h: &Hierarchy| sum3(h.total_power_exact());
    let emitted = sum3(solver.hierarchy.emitted_power());
    let expected_total = emitted / (1.0 - rho);
    let (mut prev_u, mut prev_t) = (exact_u(&solver.hierarchy), exact_t(&solver.hierarchy));
    let mut prev_fraction = solver.unshot_fraction();
    let mut ff_sum = (f64::INFINITY, f64::NEG_INFINITY);
    let mut identity_dev: f64 = 0.0;
    let mut rises = 0usize;
    let wall = Instant::now();
    while !solver.done() {
        assert!(
            solver.history.len() < max_shots,
            "rho {rho}: not done in {max_shots} shots"
        );
        let Some(rec) = solver.step().unwrap().cloned() else {
            break;
        };
        assert!(rec.unshot_fraction.is_finite() && rec.power.iter().all(|p| p.is_finite()));
        assert_eq!(rec.decode.invalid, 0);
        let j = rec.polygon;
        assert_eq!(rec.level, 0, "shooters are whole faces");
        let mut row = vec![0.0; n];
        for l in solver.last_links() {
            assert!(l.form_factor.is_finite() && l.form_factor >= 0.0, "{l:?}");
            row[l.polygon] += solver.hierarchy.area(l.polygon, l.node) * l.form_factor;
        }
        let ff = row.iter().sum::<f64>() / area[j];
        for (i, v) in row.iter_mut().enumerate() {
            *v /= area[i];
        }
        match &fbar[j] {
            Some(old) => assert!(
                old.iter()
                    .zip(&row)
                    .all(|(a, b)| (a - b).abs() <= 1e-12 * a.abs()),
                "shot {} of face {j} linked differently: {old:?} then {row:?}",
                rec.index
            ),
            None => fbar[j] = Some(row),
        }
        ff_sum = (ff_sum.0.min(ff), ff_sum.1.max(ff));

        let h = &solver.hierarchy;
        let (u, t) = (exact_u(h), exact_t(h));
        let bookkept = sum3(h.total_power());
        assert!(
            (bookkept / t - 1.0).abs() < 1e-9,
            "shot {}: total_power {bookkept} vs exact {t}",
            rec.index
        );
        let received = t - prev_t;
        let sent = received / (rho * ff);
        // 1e-9 of the power sent, or the f64 rounding of the exact sums themselves (a few
        // hundred leaf terms: <= 1e-13 of sum |A B|), whichever is larger.
        assert!(
            ((u - prev_u) - (received - sent)).abs() <= (1e-9 * sent.abs()).max(1e-12 * t),
            "shot {}: unshot changed by {} but received - sent = {}",
            rec.index,
            u - prev_u,
            received - sent
        );
        let rose =
            u > prev_u * (1.0 + 1e-12) || rec.unshot_fraction > prev_fraction * (1.0 + 1e-12);
        if rose {
            rises += 1;
            // Never while rho * s <= 1 (plain shooting): then the power that comes back is at
            // most the power sent.
            assert!(
                accel != Accel::Plain || rho * ff > 1.0,
                "shot {}: unshot rose with rho * s = {}",
                rec.index,
                rho * ff
            );
        }
        let identity = t + rho / (1.0 - rho) * u;
        identity_dev = identity_dev.max((identity / expected_total - 1.0).abs());
        prev_u = u;
        prev_t = t;
        prev_fraction = rec.unshot_fraction;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    if accel == Accel::Plain && rho * ff_sum.1 <= 1.0 {
        assert_eq!(rises, 0, "rho {rho}: unshot power rose at {rises} shots");
    }
    solver.finish();
    let report = Report::new(&gpu.name, depth, &solver);
    assert_finite_report(&report);
    assert_clean(&gpu);

    // The bound. Face means evolve exactly as B = E + G B with G(i, j) = rho Fbar(i, j) (each
    // shot sends the shooter's mean unshot radiosity). The fixed point is B* = (I - G)^-1 E,
    // and the current state is B = B* - sum_{k>=1} G^k dB, dB the faces' unshot radiosity
    // left. With G's row sums g in [g_lo, g_hi], the rows of sum_{k>=1} G^k sum to
    // c in [c_lo, c_hi], c = g / (1 - g), so B_i lies in
    // [E (1 + c_lo) - max(c M), E (1 + c_hi) - min(c m)] for dB in [m, M]. With rho close to
    // 1 both terms are amplified: dc/dg = 1 / (1 - g)^2 (1e6 at rho = 0.999).
    let g: Vec<f64> = (0..n)
        .map(|i| {
            rho * fbar
                .iter()
                .map(|r| r.as_ref().expect("every face shot")[i])
                .sum::<f64>()
        })
        .collect();
    let g_lo = g.iter().copied().fold(f64::INFINITY, f64::min);
    let g_hi = g.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(g_hi < 1.0, "rho * row sum {g_hi} >= 1: the solve diverges");
    let (c_lo, c_hi) = (g_lo / (1.0 - g_lo), g_hi / (1.0 - g_hi));
    let db: Vec<f64> = (0..n)
        .map(|p| solver.hierarchy.unshot(p, NodeId::ROOT)[0])
        .collect();
    let m = db.iter().copied().fold(f64::INFINITY, f64::min);
    let mm = db.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exact = e / (1.0 - rho);
    let lo = (e * (1.0 + c_lo) - (c_lo * mm).max(c_hi * mm)) / exact - 1.0;
    let hi = (e * (1.0 + c_hi) - (c_lo * m).min(c_hi * m)) / exact - 1.0;
    let means: Vec<f64> = (0..n)
        .map(|p| solver.hierarchy.radiosity(p, NodeId::ROOT)[0])
        .collect();
    for (p, b) in means.iter().enumerate() {
        let rel = b / exact - 1.0;
        // 1e-9: the f64 rounding of the bound's own arithmetic.
        assert!(
            rel >= lo - 1e-9 && rel <= hi + 1e-9,
            "rho {rho} face {p}: B {b} ({rel:+.3e}) outside the implied [{lo:+.3e}, {hi:+.3e}]"
        );
    }
    Stiff {
        shots: solver.history.len(),
        solve_s: solver.times.total,
        wall_s,
        unshot: solver.unshot_fraction(),
        means,
        bound: (lo, hi),
        ff_sum,
        identity_dev,
        rises,
    }
}

fn print_stiff(label: &str, rho: f64, r: &Stiff) {
    let exact = 1.0 / (1.0 - rho);
    let worst = r
        .means
        .iter()
        .map(|b| b / exact - 1.0)
        .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
    eprintln!(
        "| stiff box rho {rho} {label} | {exact:.6} | worst face {:+.2e}, implied [{:+.2e}, {:+.2e}] | {} | {:.2} s ({:.2} s wall) | unshot {:.2e}; s in [{:.5}, {:.5}]; identity dev {:.1e}; rises {} |",
        worst, r.bound.0, r.bound.1, r.shots, r.solve_s, r.wall_s, r.unshot, r.ff_sum.0, r.ff_sum.1, r.identity_dev, r.rises
    );
}

/// The implied bound must itself be tight, or the check says nothing. Its width: the
/// unshot radiosity left (1e-3 of the emitted power: up to ~2e-3 of E in one face) times
/// c ~ rho / (1 - rho), relative to E / (1 - rho): ~2e-3; plus the row sums' spread times
/// dc/dg = 1 / (1 - rho)^2, relative: spread / (1 - rho). The spread is ~1e-7 (f32) when
/// every shooter links the same leaves (LOD bias -16: always the finest level); with the
/// default bias 0.5 some shooters link a far face at a coarser level, whose centres are
/// other quadrature points, and the spread is ~1.3e-4 (measured at depth 3, R 32): x100 at
/// rho = 0.99.
fn check_stiff(rho: f64, r: &Stiff, width: f64) {
    assert!(r.unshot <= 1e-3);
    assert!(
        r.bound.0 > -width && r.bound.1 < width,
        "rho {rho}: implied bound [{:+.2e}, {:+.2e}] wider than {width:e}",
        r.bound.0,
        r.bound.1
    );
}

// Plain shooting needs ~ 6 ln(1000) / (1 - rho) shots here (~400, ~4,000, ~40,000; the
// greedy shooter takes a bit more than 1/6 of the unshot power each shot, measured 202, 2,073,
// 20,787). Depth 3 at R = 32 sees every leaf; depth 4 needs R = 128 (at R = 64 some leaves
// along the contact edges fall between pixel centres and the row sums drop 0.45 %).
#[test]
fn stiff_box_rho_0_9() {
    let r = stiff_box(0.9, Accel::Plain, 3, 32, -16.0, 2_000);
    print_stiff("plain, depth 3, R 32", 0.9, &r);
    check_stiff(0.9, &r, 3e-3);
    assert_eq!(r.rises, 0);
}

#[test]
fn stiff_box_rho_0_99() {
    let r = stiff_box(0.99, Accel::Plain, 3, 32, -16.0, 20_000);
    print_stiff("plain, depth 3, R 32", 0.99, &r);
    check_stiff(0.99, &r, 3e-3);
    assert_eq!(r.rises, 0);
}

// The default LOD bias: the bound widens to ~2e-2 (see check_stiff) and B is -1.2e-2 off in
// the worst face: the row sums' 1.3e-4 spread times 1 / (1 - rho).
#[test]
fn stiff_box_rho_0_99_default_lod_bias() {
    let r = stiff_box(0.99, Accel::Plain, 3, 32, 0.5, 20_000);
    print_stiff("plain, depth 3, R 32, LOD bias 0.5", 0.99, &r);
    check_stiff(0.99, &r, 3e-2);
}

// At depth 3 the largest per-shot sum s is 1.00245 > 1 / 0.999: the floor's and the ceiling's
// shots send back more than they send (point factors at node centres are not reciprocal), so
// plain shooting's unshot power rises at those shots and only there (asserted per shot). The
// answer is still within the bound, which depends on the row sums, not on s.
#[test]
fn stiff_box_rho_0_999() {
    let r = stiff_box(0.999, Accel::Plain, 3, 32, -16.0, 200_000);
    print_stiff("plain, depth 3, R 32", 0.999, &r);
    check_stiff(0.999, &r, 3e-3);
    assert!(r.rises > 0, "expected rises where rho * s > 1");
}

// Depth 4 (s <= 1.00069) keeps the unshot power monotone at 0.999, but takes ~70 s (20,800
// shots at R 128 on lavapipe): a benchmark figure for docs/stability.md.
#[test]
#[ignore = "benchmark: ~70 s on lavapipe"]
fn stiff_box_rho_0_999_depth_4_monotone() {
    let r = stiff_box(0.999, Accel::Plain, 4, 128, -16.0, 200_000);
    print_stiff("plain, depth 4, R 128", 0.999, &r);
    check_stiff(0.999, &r, 3e-3);
    assert_eq!(r.rises, 0);
}

// Overshooting (SolveSettings::overshoot): each shooter with positive unshot radiosity also
// sends its share of the ambient unshot radiosity, leaving itself a negative residual.
// Unshot power is then not monotone; the invariants kept instead are the same conservation
// per shot (unshot changes by received - sent, sent now including the overshoot) and the
// bookkeeping identity, both checked at every shot by stiff_box. The answer must lie within
// the same implied bound.
fn accelerated_pair(rho: f64, accel: Accel, max_shots: usize) -> (Stiff, Stiff) {
    let plain = stiff_box(rho, Accel::Plain, 3, 32, -16.0, max_shots);
    let fast = stiff_box(rho, accel, 3, 32, -16.0, max_shots);
    let label = match accel {
        Accel::Plain => "plain",
        Accel::Overshoot => "overshoot",
        Accel::Relax => "relax",
    };
    print_stiff("plain, depth 3, R 32", rho, &plain);
    print_stiff(&format!("{label}, depth 3, R 32"), rho, &fast);
    check_stiff(rho, &fast, 3e-3);
    // Same answer: both lie within their implied bounds (asserted in stiff_box), so they
    // differ by at most the union of the two.
    let width = plain.bound.1.max(fast.bound.1) - plain.bound.0.min(fast.bound.0);
    for (a, b) in plain.means.iter().zip(&fast.means) {
        assert!((a / b - 1.0).abs() <= width + 1e-9, "rho {rho}: {a} vs {b}");
    }
    (plain, fast)
}

#[test]
fn overshooting_keeps_conservation_and_the_answer_rho_0_9() {
    accelerated_pair(0.9, Accel::Overshoot, 4_000);
}

#[test]
fn overshooting_keeps_conservation_and_the_answer_rho_0_99() {
    accelerated_pair(0.99, Accel::Overshoot, 40_000);
}

// The acceleration itself: fewer shots to unshot 1e-3 than plain shooting. The first version
// (c63b2f4) took exactly twice as many shots: the overshooting face's negative residual was the
// largest magnitude, so the next shot paid it straight back. Negative unshot power is now
// ranked at 1/16 of its magnitude in the shooter choice. Measured here (depth 3, R 32):
// rho 0.9: 149 vs 202 shots; rho 0.99: 1,702 vs 2,073; rho 0.999: 22,661 vs 20,787 (no gain at
// 0.999 in this configuration: see docs/stability.md), so only the first two are asserted.
#[test]
fn overshooting_needs_fewer_shots() {
    for (rho, cap) in [(0.9, 4_000), (0.99, 40_000)] {
        let (plain, over) = accelerated_pair(rho, Accel::Overshoot, cap);
        assert!(
            over.shots < plain.shots,
            "rho {rho}: overshooting took {} shots, plain {}",
            over.shots,
            plain.shots
        );
    }
}

// The figure for docs/stability.md at rho 0.999, where overshooting gains nothing here.
#[test]
#[ignore = "benchmark: ~35 s on lavapipe"]
fn overshooting_at_rho_0_999() {
    let (plain, over) = accelerated_pair(0.999, Accel::Overshoot, 200_000);
    assert!(over.shots > 0 && plain.shots > 0);
}

// Over-relaxation (SolveSettings::relax): shooters with positive unshot radiosity send omega dB,
// omega from the SOR optimum for the measured return fraction (here rho * s, about rho). The
// invariants are overshooting's (conservation and bookkeeping at every shot, the answer within
// the implied bound), and it must pay at every rho: a model of this box (6 faces, exact
// closed-box form factors, greedy choice) predicts 88 / 424 / 2,459 shots against plain
// shooting's 202 / 2,074 / 20,793 at rho 0.9 / 0.99 / 0.999. Held: at most half the shots at
// 0.9 and a quarter at 0.99 and 0.999. Measured: 88 / 423 / 2,457 against 202 / 2,073 / 20,787.
#[test]
fn relaxation_keeps_the_answer_in_far_fewer_shots() {
    for (rho, cap, ratio) in [
        (0.9, 4_000, 0.5),
        (0.99, 40_000, 0.25),
        (0.999, 200_000, 0.25),
    ] {
        let (plain, fast) = accelerated_pair(rho, Accel::Relax, cap);
        assert!(
            (fast.shots as f64) < ratio * plain.shots as f64,
            "rho {rho}: relaxation took {} shots, plain {}",
            fast.shots,
            plain.shots
        );
    }
    // Below a return fraction of 0.85 the scene is not stiff and relaxation stays off
    // (omega 1): the same solve as plain shooting, shot for shot.
    let plain = stiff_box(0.5, Accel::Plain, 3, 32, -16.0, 1_000);
    let relaxed = stiff_box(0.5, Accel::Relax, 3, 32, -16.0, 1_000);
    assert_eq!(plain.shots, relaxed.shots);
    assert_eq!(plain.means, relaxed.means);
}

// The ambient term (Cohen et al. 1988, `render --ambient`): early in a stiff solve most of the
// answer is still unshot; `B + rho * ambient`, ambient = sum(A dB) / sum(A) / (1 - mean rho),
// adds the interreflection that the unshot power will bring, which in a closed box of uniform
// rho is exact for uniform dB. Expected: after 24 shots (four per face) at rho 0.99 the faces
// show B far below E / (1 - rho) = 100, and with the ambient term within 1 % of it (the faces'
// dB are not quite uniform: the greedy order leaves them within a few percent of each other).
#[test]
fn the_ambient_term_shows_a_stiff_box_near_its_answer_early() {
    let rho = 0.99;
    let scene = closed_box([1.0, 1.3, 0.8], rho, 1.0);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.patch_size = 1.3 / 8.0 * 1.0001;
    s.hierarchy.shooter_size = 10.0;
    s.max_res = 32;
    s.min_res = 32;
    s.lod_bias = -16.0;
    s.shots = Some(24);
    let gpu = gpu();
    let mut solver = new_solver(&gpu, &scene, &s);
    solver.run(|_| {}).unwrap();
    solver.finish();
    let h = &solver.hierarchy;
    let ambient = miprad::render::ambient_term(&scene, h);
    let exact = 1.0 / (1.0 - rho);
    let (mut without, mut with) = (0.0f64, 0.0f64);
    for p in 0..scene.polygons.len() {
        let b = h.radiosity(p, NodeId::ROOT)[0];
        let shown = b + rho * ambient[0];
        assert!(shown.is_finite());
        without = without.max((b / exact - 1.0).abs());
        with = with.max((shown / exact - 1.0).abs());
    }
    eprintln!(
        "| ambient term, stiff box rho {rho} after 24 shots | B = {exact:.0} | worst face B {:.1} % off; B + rho * ambient {:+.2e} | 24 | |",
        -100.0 * without,
        with
    );
    assert!(
        without > 0.5,
        "the test needs most of the answer unshot: {without}"
    );
    assert!(with < 1e-2, "with the ambient term: {with}");
    assert_clean(&gpu);
}

// ---------------------------------------------------------------------------------------------
// Extreme geometry and range

/// `scene` with every corner multiplied by `k`.
fn scaled_scene(scene: &Scene, k: f64) -> Scene {
    let mut out = scene.clone();
    for p in &mut out.polygons {
        let c: Vec<DVec3> = p.corners[..p.sides as usize]
            .iter()
            .map(|c| *c * k)
            .collect();
        *p = Polygon::new(&c, p.reflectance, p.emission, p.object);
    }
    out
}

// A closed box lit by its ceiling, solved with the default settings (which scale with the
// scene). Form factors are scale invariant and nothing in the pipeline has an absolute
// epsilon (the near plane, the horizon clip and the on-edge test are relative to the scene or
// to the edge), so at power-of-two scales, where every f32 and f64 operation scales exactly,
// the object means must be bit-identical. At decimal scales the rounding of the scaled
// corners differs, a few edge pixels flip per shot and the shooter order can change (1,335
// instead of 1,337 shots at 1e4): measured 4.1e-4 (1e-3) and 8.7e-4 (1e4) relative over
// ~1,300 shots; 2e-3 holds them, below the method's own error (0.5 %).
#[test]
fn closed_box_at_1e_minus_3_1_and_1e4_units_gives_the_same_radiosity() {
    let mut base = closed_box([1.0, 1.3, 0.8], 0.6, 0.0);
    base.polygons[1].emission = [1.0; 3];
    let gpu = gpu();
    let reference = solve_means(&gpu, &base, &settings(&base, Variant::HybridClamp));
    for (k, tol) in [
        (1.0 / 1024.0, 0.0),
        (8192.0, 0.0),
        (1e-3, 2e-3),
        (1e4, 2e-3),
    ] {
        let scene = scaled_scene(&base, k);
        let means = solve_means(&gpu, &scene, &settings(&scene, Variant::HybridClamp));
        let mut worst: f64 = 0.0;
        for ((name, a), (_, b)) in reference.iter().zip(&means) {
            let rel = (b[0] / a[0] - 1.0).abs();
            worst = worst.max(rel);
            assert!(rel <= tol, "scale {k} {name}: {} vs {}", b[0], a[0]);
        }
        eprintln!("| closed box (ceiling light) at scale {k:e} | B as at scale 1 | max rel diff {worst:.1e} (limit {tol:e}) | default | |");
    }
    assert_clean(&gpu);
}

/// A unit-length wall of height `h` (emitter, y = 0, facing +y) on a floor of width `w`
/// (receiver, z = 0), sharing the edge along x: Howell C-14.
fn wall_on_floor(w: f64, h: f64, rho: f64) -> Scene {
    let wall = quad(
        [[0., 0., 0.], [0., 0., h], [1., 0., h], [1., 0., 0.]],
        0.0,
        1.0,
        0,
    );
    let floor = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., w, 0.], [0., w, 0.]],
        rho,
        0.0,
        1,
    );
    Scene::from_polygons(
        "c14",
        vec![wall, floor],
        vec!["emitter".into(), "receiver".into()],
    )
}

/// The receiver's mean B after a full solve (the receiver sees only the emitter, rho 0).
fn receiver_b(gpu: &Gpu, scene: &Scene, s: &SolveSettings) -> f64 {
    mean_of(&solve_means(gpu, scene, s), "receiver")[0]
}

// Receivers in contact with the shooter along an edge, where F(x -> shooter) rises to 0.5
// with an infinite slope. Expected: rho * C-14. The analytic variants evaluate F at node
// centres; the midpoint rule's error along the contact line is O(h) in the leaf size h
// relative to the receiver (-0.08 % for the unit squares in tests/solve.rs; here -0.02 % for
// H = 2: 0.5 % bounds it). Thin strips along the contact line: see
// `thin_strips_along_a_contact_edge`.
#[test]
fn receivers_in_contact_along_an_edge_match_c14() {
    let gpu = gpu();
    for (w, h) in [(1.0, 2.0), (2.0, 1.0)] {
        let exact_ff = closed_form::perpendicular_rectangles(1.0, w, h);
        let scene = wall_on_floor(w, h, 0.5);
        let b = receiver_b(&gpu, &scene, &settings(&scene, Variant::HybridClamp));
        let exact = 0.5 * exact_ff;
        let rel = b / exact - 1.0;
        eprintln!(
            "| contact edge C-14 W {w} H {h} | {exact:.7} | {b:.7} ({rel:+.2e}) | default | |"
        );
        assert!(rel.abs() < 5e-3, "W {w} H {h}: {b} vs {exact}");
    }
    assert!((closed_form::perpendicular_rectangles(1.0, 1.0, 2.0) - 0.2328526).abs() < 1e-6);
    assert_clean(&gpu);
}

// Thin strips along the contact edge: a 1 x 0.01 emitter standing on a unit floor, and a
// 1 x 0.01 floor strip at the foot of a unit emitter wall. Expected rho * C-14. Both strips are
// cut into pieces a patch long (`run::mesh`); the receivers' leaves are then linked at their
// own level and the GPU matches the midpoint rule on them (held to 1 %). That rule is what
// limits the thin emitter: at the default patch size (1/128 of the scene, 0.011, more than
// the emitter's height H) the floor's first leaf row is decided at its centre, where F has
// already fallen: -2.8 %; at patch size H / 2, -0.7 % (held to 2 % of C-14). Measured
// (hybrid-clamp): -2.9 % at the default, -0.8 % at H / 2, and the floor strip -1.9e-5. Before
// findings 4 and 8 were fixed: -68 % and -97 %. Pixel counting (not held): -0.4 % and -82 %
// (the strip at the wall's foot lies in the hemicube's horizon rows). Kept whole
// (`--max-aspect 0`), the floor strip is +0.5 % (finding 8's fix alone) but the thin emitter
// -55 %: shooting from its centre, the hemicube sees the floor beside the strip's far ends at
// 0.6 degrees below its horizon, sub-pixel.
#[test]
fn thin_strips_along_a_contact_edge() {
    let gpu = gpu();
    for (w, h, patch) in [
        (0.01, 1.0, None),
        (1.0, 0.01, None),
        (1.0, 0.01, Some(0.005)),
    ] {
        let exact = 0.5 * closed_form::perpendicular_rectangles(1.0, w, h);
        let whole = wall_on_floor(w, h, 0.5);
        let mut s = settings(&whole, Variant::HybridClamp);
        if let Some(p) = patch {
            s.hierarchy.patch_size = p;
        }
        let scene = miprad::run::mesh(&whole, &s);
        assert!(scene.polygons.len() > 2, "the strip is cut");
        let b = receiver_b(&gpu, &scene, &s);
        let mut sp = s.clone();
        sp.variant = Variant::Hemicube;
        let pixel = receiver_b(&gpu, &scene, &sp);
        let hier = Hierarchy::new(&scene, &s.hierarchy).unwrap();
        let mid = object_midpoint_b(&scene, &hier, 1, &whole.polygons[0].corners);
        let rel = b / exact - 1.0;
        eprintln!(
            "| thin strip, C-14 W {w} H {h}, patch {:.4} ({} polygons) | {exact:.7} | {b:.7} ({rel:+.2e}; leaf midpoint rule {:+.2e}), hemicube {:+.2e} | default | |",
            s.hierarchy.patch_size,
            scene.polygons.len(),
            mid / exact - 1.0,
            pixel / exact - 1.0
        );
        assert!(
            (b / mid - 1.0).abs() < 1e-2,
            "W {w} H {h}: {b} vs midpoint {mid}"
        );
        if patch.is_some() || w < h {
            assert!(rel.abs() < 2e-2, "W {w} H {h}: {b} vs {exact}");
        }
    }
    assert_clean(&gpu);
}

// A receiver wall that crosses the shooter's horizon: the emitter is the floor z = 0, the
// wall y = 0 runs from z = -0.3 to z = 0.7. The part below the floor's plane is outside the
// floor's hemicube and sees only the floor's back, so it receives nothing; the part above is
// C-14 with W = 0.7, H = 1. Expected mean: rho * F(upper -> floor) * 0.7. The horizon line
// z = 0 sits at v = 0.3 of the wall, not on a node edge, so one row of nodes straddles it and
// is decided by its centre: an O(h) error, h = 1/128 of the scene (measured below).
#[test]
fn a_receiver_crossing_the_shooters_horizon_receives_only_above_it() {
    let floor = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
        0.0,
        1.0,
        0,
    );
    let wall = quad(
        [[0., 0., -0.3], [0., 0., 0.7], [1., 0., 0.7], [1., 0., -0.3]],
        0.5,
        0.0,
        1,
    );
    let scene = Scene::from_polygons(
        "horizon",
        vec![floor, wall],
        vec!["emitter".into(), "receiver".into()],
    );
    let gpu = gpu();
    let exact = 0.5 * closed_form::perpendicular_rectangles(1.0, 0.7, 1.0) * 0.7;
    let s = settings(&scene, Variant::HybridClamp);
    let b = receiver_b(&gpu, &scene, &s);
    let rel = b / exact - 1.0;
    eprintln!("| receiver crossing the shooter's horizon | {exact:.7} | {b:.7} ({rel:+.2e}) | default | |");
    assert!(rel.abs() < 1e-2, "{b} vs {exact}");
    // Below the horizon: leaves entirely below z = 0 (u <= 0.3: the wall's u runs from its
    // corner 0 at z = -0.3 to corner 1 at z = 0.7) see only the floor's back, but a coarse
    // node that straddles the horizon (the mip level may pick one) is decided by its centre
    // and pushes its F down to all its leaves (measured below); 1e-3 of the wall's mean
    // bounds it.
    let solved = miprad::run::solve(&gpu, &scene, &s, |_| {}).unwrap();
    let h = &solved.hierarchy;
    let mut below: f64 = 0.0;
    for (node, b) in h.leaves(1) {
        let (_, _, u1, _) = node.uv_rect();
        if u1 <= 0.3 {
            below = below.max(b[0]);
        }
    }
    eprintln!(
        "| receiver crossing the horizon: largest leaf B below it | 0 | {below:.2e} ({:.1e} of the mean) | default | |",
        below / b
    );
    assert!(below <= 1e-3 * b, "a leaf below the horizon got {below}");
    assert_clean(&gpu);
}

/// `rho * sum_leaves A F(leaf centre -> shooter) / A` of polygon `p`: what the analytic
/// variants converge to when every leaf is linked at its own level (the midpoint rule on the
/// hierarchy's leaves), computed with the f64 twin.
fn leaf_midpoint_b(scene: &Scene, h: &Hierarchy, p: usize, shooter: usize) -> f64 {
    leaf_midpoint_b_to(scene, h, p, &scene.polygons[shooter].corners)
}

/// [`leaf_midpoint_b`] of every polygon of `object`, area-weighted, towards the emitter with
/// corners `sc` (point factors add up over an emitter's pieces, so a cut emitter is one).
fn object_midpoint_b(scene: &Scene, h: &Hierarchy, object: usize, sc: &[DVec3; 4]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (p, poly) in scene.polygons.iter().enumerate() {
        if poly.object == object {
            num += leaf_midpoint_b_to(scene, h, p, sc) * poly.area;
            den += poly.area;
        }
    }
    num / den
}

fn leaf_midpoint_b_to(scene: &Scene, h: &Hierarchy, p: usize, sc: &[DVec3; 4]) -> f64 {
    let poly = &scene.polygons[p];
    let (mut num, mut den) = (0.0, 0.0);
    for (node, _) in h.leaves(p) {
        let a = h.area(p, node);
        num += a * point_to_polygon(node.centre(poly), poly.normal, sc).max(0.0);
        den += a;
    }
    poly.reflectance[0] * num / den
}

/// A unit wall (emitter, x = 0, facing +x) over a floor `l` long and 1 wide.
fn wall_over_long_floor(l: f64) -> Scene {
    let wall = quad(
        [[0., 0., 0.], [0., 1., 0.], [0., 1., 1.], [0., 0., 1.]],
        0.0,
        1.0,
        0,
    );
    let floor = quad(
        [[0., 0., 0.], [l, 0., 0.], [l, 1., 0.], [0., 1., 0.]],
        0.5,
        0.0,
        1,
    );
    Scene::from_polygons(
        "grazing",
        vec![wall, floor],
        vec!["emitter".into(), "receiver".into()],
    )
}

// Grazing receivers: the far floor is seen from the wall at ~1/L to its plane, as slivers of
// 1-2 pixel rows in the hemicube. Expected rho * C-14 (W = L, H = 1), to 1 %: the floor is cut
// into L unit pieces (`run::mesh`, aspect > 2), leaves 0.125 (patch size 0.16, the default
// diag / 128 at L = 20), whose midpoint rule is -0.07 % off C-14. Two bugs made this -6.8 %
// (L 20) and -99 % (L 100) before: whole L x 1 polygons get L:1 nodes, decided by centres far
// from the contact edge (finding 4), and lavapipe's NaN parameter derivatives in 2x2 quads
// that straddle two primitives picked mip level 0 on every 1-2 row sliver (finding 8).
// Measured: hybrid-clamp -0.24 % (L 20), hemicube +1e-4.
#[test]
fn a_long_floor_seen_at_grazing_angles_matches_c14() {
    let gpu = gpu();
    for l in [20.0, 100.0] {
        let whole = wall_over_long_floor(l);
        let exact = 0.5 * closed_form::perpendicular_rectangles(1.0, l, 1.0);
        let mut s = settings(&whole, Variant::HybridClamp);
        s.hierarchy.patch_size = 0.16;
        let scene = miprad::run::mesh(&whole, &s);
        assert_eq!(scene.polygons.len(), 1 + l as usize);
        let b = receiver_b(&gpu, &scene, &s);
        let mut sp = s.clone();
        sp.variant = Variant::Hemicube;
        let pixel = receiver_b(&gpu, &scene, &sp);
        let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
        let mid = object_midpoint_b(&scene, &h, 1, &scene.polygons[0].corners);
        eprintln!(
            "| grazing: unit wall over a {l} x 1 floor, cut into {l} pieces (depth {}) | {exact:.7} | hybrid-clamp {b:.7} ({:+.2e}; leaf midpoint rule {:+.2e}), hemicube {pixel:.7} ({:+.2e}) | default | |",
            h.depth(1),
            b / exact - 1.0,
            mid / exact - 1.0,
            pixel / exact - 1.0
        );
        assert!((b / exact - 1.0).abs() < 1e-2, "L {l}: {b} vs {exact}");
        assert!(
            (pixel / exact - 1.0).abs() < 1e-2,
            "L {l} hemicube: {pixel} vs {exact}"
        );
    }
    assert_clean(&gpu);
}

// The same floor kept whole (`--max-aspect 0`): the GPU now matches the midpoint rule on the
// hierarchy's L:1 leaves (1 %), and that rule is what is off C-14: the 20 x 1 floor gets depth
// 5 from sqrt(area), leaves 0.625 x 0.031, and the row along the contact edge is decided at
// x = 0.31: -6.7 %. Splitting is what fixes it (above).
#[test]
fn a_long_floor_kept_whole_matches_its_own_midpoint_rule() {
    let gpu = gpu();
    for l in [20.0, 100.0] {
        let scene = wall_over_long_floor(l);
        let exact = 0.5 * closed_form::perpendicular_rectangles(1.0, l, 1.0);
        let mut s = settings(&scene, Variant::HybridClamp);
        s.hierarchy.max_aspect = 0.0;
        assert_eq!(miprad::run::mesh(&scene, &s).polygons.len(), 2);
        let b = receiver_b(&gpu, &scene, &s);
        let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
        let midpoint = leaf_midpoint_b(&scene, &h, 1, 0);
        eprintln!(
            "| grazing: unit wall over a {l} x 1 floor kept whole (depth {}) | {exact:.7} | hybrid-clamp {b:.7} ({:+.2e}; leaf midpoint rule {:+.2e}) | default | |",
            h.depth(1),
            b / exact - 1.0,
            midpoint / exact - 1.0,
        );
        assert!(
            (b / midpoint - 1.0).abs() < 1e-2,
            "L {l}: {b} vs midpoint {midpoint}"
        );
    }
    assert_clean(&gpu);
}

// The mip level the hardware picks follows the pixel's footprint, also on slivers one or two
// pixel rows tall: the unit wall's shot over the 20 x 1 floor cut into unit pieces (depth 3,
// the texture's 3 levels), every top-face pixel on a piece checked against the level computed
// here from ray differentials: rho = the larger of the parameter's changes over one pixel in x
// and y (central differences on the piece's plane, in texels), lod = log2(rho) + bias, level =
// depth - clamp(ceil(lod + 0.5) - 1, 0, depth) (Vulkan's nearest-mip rule). Allowed: one level
// (the device may approximate rho, within sqrt 2, and differences over a 2x2 quad are one-
// sided). Before finding 8's fix the quads straddling two pieces had a NaN LOD and level 0:
// every 1-2 row sliver was linked at its leaves (3 levels too fine).
#[test]
fn mip_levels_follow_the_pixel_footprint_on_slivers() {
    let gpu = gpu();
    let whole = wall_over_long_floor(20.0);
    let mut s = settings(&whole, Variant::Analytic);
    s.hierarchy.patch_size = 0.16;
    let scene = miprad::run::mesh(&whole, &s);
    let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
    let depth = h.depth(1);
    assert_eq!((depth, h.max_depth()), (3, 3));
    let mut hemicube = miprad::run::hemicube_for(&gpu, &scene, &h, &s).unwrap();
    let res = 256u32;
    let shot = root_shot(&scene, 0, res);
    let rb = hemicube.render(&shot).unwrap();
    // The top face: right = tangent, row 0 = +bitangent (n x t); the floor is z = 0.
    let n = shot.normal;
    let t = shot.tangent.normalize();
    let b = n.cross(t);
    let hit = |sx: f64, sy: f64| {
        let dir = n + sx * t - sy * b;
        shot.centre - shot.centre.z / dir.z * dir
    };
    let step = 2.0 / f64::from(res);
    let texels = f64::from(1u32 << depth);
    let (mut checked, mut exact, mut worst, mut slivers) = (0, 0, 0i32, 0);
    for py in res / 2 + 1..res {
        let sy = (f64::from(py) + 0.5) * step - 1.0;
        let row_span = hit(0.0, sy - 0.5 * step).x - hit(0.0, sy + 0.5 * step).x;
        for px in 0..res {
            let sx = (f64::from(px) + 0.5) * step - 1.0;
            let q = hit(sx, sy);
            if !(q.x > 0.0 && q.x < 20.0 && q.y > 0.0 && q.y < 1.0) {
                continue;
            }
            let piece = 1 + q.x.floor() as usize;
            let frac = q.x - q.x.floor();
            if !(1e-3..=1.0 - 1e-3).contains(&frac) {
                continue; // on a border between pieces: either may win the pixel
            }
            let p = rb.pixels[(py * 3 * res + px) as usize];
            assert_eq!(p[0] as usize, piece + 1, "pixel ({px},{py}) sees {q:?}");
            let dx = 0.5 * (hit(sx + step, sy) - hit(sx - step, sy));
            let dy = 0.5 * (hit(sx, sy + step) - hit(sx, sy - step));
            // The piece's parameter is (x - floor(x), y): the changes are the x, y components.
            let rho = texels * dx.truncate().length().max(dy.truncate().length());
            let lod = rho.log2() + f64::from(s.lod_bias);
            let m = ((lod + 0.5).ceil() - 1.0).clamp(0.0, f64::from(depth));
            let want = i32::from(depth) - m as i32;
            let got = p[2] as i32;
            worst = worst.max((got - want).abs());
            exact += usize::from(got == want);
            checked += 1;
            if row_span > 0.3 {
                slivers += 1;
            }
            assert!(
                (got - want).abs() <= 1,
                "pixel ({px},{py}) on piece {piece} at x {:.3}: level {got}, footprint asks {want} (rho {rho:.2})",
                q.x
            );
        }
    }
    eprintln!(
        "| mip level vs pixel footprint, 20 x 1 floor in unit pieces | within 1 level | {checked} pixels ({slivers} on rows spanning > 0.3 of a piece): {exact} exact, worst {worst} | 1 | |"
    );
    assert!(
        checked > 1000 && slivers > 100,
        "{checked} pixels, {slivers} on slivers"
    );
    assert_clean(&gpu);
}

// Cutting makes T-junctions: a 5 x 5 x 1 closed box, its four 5 x 1 walls cut into 5 pieces
// each, the floor and ceiling whole, so the walls' cut points lie on the floor's and ceiling's
// edges. A crack along such an edge would show in a hemicube as a pixel that sees nothing
// (everything around the shooter is closed). Expected: no empty pixel anywhere in the face
// viewports but the one row of each side face that lies on the shooter's plane (clipped),
// for shots from the floor, the ceiling and two wall pieces at R 256.
#[test]
fn cut_walls_leave_no_cracks_at_t_junctions() {
    let whole = closed_box([5.0, 5.0, 1.0], 0.5, 1.0);
    let s = settings(&whole, Variant::Analytic);
    let scene = miprad::run::mesh(&whole, &s);
    assert_eq!((scene.polygons.len(), scene.split_polygons), (22, 4));
    // The floor and the ceiling hold the walls' 4 x 4 cut points each; the pieces none.
    let stitched: Vec<usize> = scene.polygons.iter().map(|p| p.stitches.len()).collect();
    assert_eq!(
        stitched.iter().filter(|&&n| n == 16).count(),
        2,
        "{stitched:?}"
    );
    assert_eq!(stitched.iter().sum::<usize>(), 32, "{stitched:?}");
    let gpu = gpu();
    let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
    let mut hemicube = miprad::run::hemicube_for(&gpu, &scene, &h, &s).unwrap();
    let res = 256u32;
    let (mut seen, mut empty_off_horizon) = (0usize, 0usize);
    for shooter in [0, 1, 2, 9] {
        let shot = root_shot(&scene, shooter, res);
        let rb = hemicube.render(&shot).unwrap();
        for face in 0..5 {
            let (x0, y0, w, hgt) = miprad::radiosity::hemicube::viewport(face, res);
            for y in y0..y0 + hgt {
                let edge_row = face > 0 && (y == y0 || y == y0 + hgt - 1);
                for x in x0..x0 + w {
                    let p = rb.pixels[(y * 3 * res + x) as usize];
                    if p[0] != 0.0 {
                        seen += 1;
                    } else if !edge_row {
                        empty_off_horizon += 1;
                    }
                }
            }
        }
    }
    eprintln!(
        "| closed 5 x 5 x 1 box, walls cut into 5 (T-junctions on the floor's edges) | no crack pixel | {seen} pixels seen, {empty_off_horizon} empty off the horizon rows | 4 | |"
    );
    assert!(seen > 4 * 2 * 256 * 256);
    assert_eq!(empty_off_horizon, 0, "crack pixels at the T-junctions");
    assert_clean(&gpu);
}

/// A square of side `a` centred at `c`, in the plane z = c.z, facing +z (`up`) or -z.
fn square(c: [f64; 3], a: f64, up: bool, rho: f64, e: f64, object: usize) -> Polygon {
    let h = 0.5 * a;
    let [x, y, z] = c;
    let mut q = [
        [x - h, y - h, z],
        [x + h, y - h, z],
        [x + h, y + h, z],
        [x - h, y + h, z],
    ];
    if !up {
        q.swap(1, 3);
    }
    quad(q, rho, e, object)
}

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
// visibility can link (ORACLES: small receivers alias; the analytic value only fixes the
// magnitude of a node once it is seen). Held here: no NaN, B in [0, exact] (never more: a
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
    let solved = miprad::run::solve(&gpu, &scene, &s, |_| {}).unwrap();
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

/// A 4 x 1 floor (rho 0.5) under three 0.5 x 0.5 lights at height 1 (rho 0) with emissions
/// `e` (RGB each), at x = 0.5, 2, 3.5.
fn three_lights(e: [[f64; 3]; 3]) -> Scene {
    let floor = quad(
        [[0., 0., 0.], [4., 0., 0.], [4., 1., 0.], [0., 1., 0.]],
        0.5,
        0.0,
        0,
    );
    let mut polys = vec![floor];
    for (k, x) in [0.5, 2.0, 3.5].into_iter().enumerate() {
        let mut l = square([x, 0.5, 1.0], 0.5, false, 0.0, 0.0, 1 + k);
        l.emission = e[k];
        polys.push(l);
    }
    Scene::from_polygons(
        "three lights",
        polys,
        vec!["floor".into(), "l0".into(), "l1".into(), "l2".into()],
    )
}

/// Every floor leaf's B after a solve that shoots until nothing is left (`until` 0: the
/// floor sees only the lights, which reflect nothing, so the solve ends once every light and
/// then every floor node has shot) at a fixed hemicube resolution (so each light's shot links
/// the same nodes whatever its power).
fn floor_leaves(gpu: &Gpu, scene: &Scene) -> Vec<[f64; 3]> {
    let mut s = settings(scene, Variant::HybridClamp);
    s.until = Some(0.0);
    s.shots = Some(10_000);
    s.max_res = 128;
    s.min_res = 128;
    let solved = miprad::run::solve(gpu, scene, &s, |_| {}).unwrap();
    assert!(solved.report.shots < 10_000);
    assert_finite_report(&solved.report);
    solved.hierarchy.leaves(0).map(|(_, b)| b).collect()
}

// Emission spanning 1e-6 to 1e6 in one scene. Radiosity is linear in emission, so each floor
// leaf's B with all three lights on must be the sum of its B with each light alone. Two
// versions: each light in its own channel (red 1e6, green 1, blue 1e-6), where the 1e-6
// light's contribution is all the blue channel holds, so nothing may be dropped for being 12
// orders below the scene's total (no threshold on absolute power, no flush to zero); and
// white lights, where the sum is dominated by the 1e6 light. Tolerance 1e-12 relative: the
// links are the same in every solve (fixed R, same geometry), so the only difference is the
// order of f64 additions (a few per leaf).
#[test]
fn emission_from_1e_minus_6_to_1e6_in_one_scene_is_linear() {
    let gpu = gpu();
    let e = [1e6, 1.0, 1e-6];
    let coloured = |on: [bool; 3]| {
        let mut m = [[0.0; 3]; 3];
        for k in 0..3 {
            if on[k] {
                m[k][k] = e[k];
            }
        }
        m
    };
    let white = |on: [bool; 3]| {
        let mut m = [[0.0; 3]; 3];
        for k in 0..3 {
            if on[k] {
                m[k] = [e[k]; 3];
            }
        }
        m
    };
    for (label, make) in [
        (
            "channel per light",
            &coloured as &dyn Fn([bool; 3]) -> [[f64; 3]; 3],
        ),
        ("white", &white),
    ] {
        let all = floor_leaves(&gpu, &three_lights(make([true; 3])));
        let alone: Vec<Vec<[f64; 3]>> = (0..3)
            .map(|k| {
                let mut on = [false; 3];
                on[k] = true;
                floor_leaves(&gpu, &three_lights(make(on)))
            })
            .collect();
        let mut worst: f64 = 0.0;
        let mut smallest = f64::INFINITY;
        for (i, b) in all.iter().enumerate() {
            for c in 0..3 {
                let sum: f64 = alone.iter().map(|a| a[i][c]).sum();
                if sum > 0.0 {
                    smallest = smallest.min(sum);
                }
                let err = (b[c] - sum).abs() / sum.abs().max(f64::MIN_POSITIVE);
                worst = worst.max(err);
                assert!(
                    err <= 1e-12,
                    "{label}: leaf {i} channel {c}: {} vs sum {sum}",
                    b[c]
                );
            }
        }
        eprintln!("| emission 1e-6..1e6, {label} | B = sum of each light's B | max rel diff {worst:.1e}; smallest B {smallest:.2e} | until 0 | |");
    }
    // Not a check, a figure for the docs: the default stop (unshot below 1 % of the emitted
    // power, channels and lights summed) ends before the weaker lights ever shoot.
    let scene = three_lights(coloured([true; 3]));
    let means = solve_means(&gpu, &scene, &settings(&scene, Variant::HybridClamp));
    eprintln!(
        "| emission 1e-6..1e6, channel per light, default stop | green, blue > 0 | floor B {:?} | default | weaker lights never shot |",
        mean_of(&means, "floor")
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
    let mut solver = new_solver(&gpu, &scene, &whole);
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

    let solved = miprad::run::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_finite_report(&solved.report);
    let (above, mean, n, tight) = ceiling_above_light(&scene, &solved.hierarchy);
    let wide_scene = room_with_light(1e-2);
    let wide = miprad::run::solve(&gpu, &wide_scene, &s, |_| {}).unwrap();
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
    let solved = miprad::run::solve(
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

// Coplanar overlapping polygons: a second floor quad (rho 0.2) lying in the floor's plane
// over half of it, and a third one exactly on top of it (same corners, rho 0.8), in a box lit
// by its ceiling. Which one wins a pixel is up to the rasteriser's depth test between equal
// depths (z-fighting), but the result must be deterministic: two solves, on two devices
// opened one after the other, give bit-identical object means and shot records; and it must be
// sane: finite, and the total power within the closed box's bound (every reflectance <= 0.8).
// The loader does not warn about overlaps (not implemented; docs/stability.md).
#[test]
fn coplanar_overlapping_polygons_give_a_deterministic_result() {
    let mut scene = closed_box([1.0, 1.0, 1.0], 0.5, 0.0);
    scene.polygons[1].emission = [1.0; 3];
    let half = [
        [0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0],
        [0.5, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ];
    scene.polygons.push(quad(half, 0.2, 0.0, 6));
    scene.polygons.push(quad(half, 0.8, 0.0, 7));
    scene.objects.push("overlay a".into());
    scene.objects.push("overlay b".into());
    let run = || {
        let gpu = gpu();
        let solved = miprad::run::solve(
            &gpu,
            &scene,
            &settings(&scene, Variant::HybridClamp),
            |_| {},
        )
        .unwrap();
        assert_clean(&gpu);
        solved.report
    };
    let (a, b) = (run(), run());
    assert_finite_report(&a);
    assert_eq!(a.shots, b.shots);
    for (x, y) in a.objects.iter().zip(&b.objects) {
        assert_eq!(x.mean_radiosity, y.mean_radiosity, "{}", x.name);
    }
    for (x, y) in a.history.iter().zip(&b.history) {
        assert_eq!((x.polygon, x.level, x.links), (y.polygon, y.level, y.links));
        assert_eq!(x.unshot_fraction, y.unshot_fraction);
    }
    let emitted: f64 = a.power.emitted.iter().sum();
    let total: f64 = a.power.total.iter().sum();
    assert!(
        total >= emitted && total <= emitted / (1.0 - 0.8) * 1.01,
        "{total} vs {emitted}"
    );
    eprintln!(
        "| coplanar overlapping polygons (z-fighting), two runs | bit-identical | identical over {} shots; overlays B {:.4} / {:.4} | default | no loader warning |",
        a.shots, a.objects[6].mean_radiosity[0], a.objects[7].mean_radiosity[0]
    );
}

// ---------------------------------------------------------------------------------------------
// Polygon and node counts at the ID encoding's limits

// More than 65,536 polygons: a 265 x 265 grid of 0.01 quads (70,225 polygons) under a unit
// light 1 above its middle; patch size 1, so every quad is a single node (depth 0). IDs are
// written as f32 `polygon + 1`, exact below 2^24, so a 16-bit limit anywhere would alias
// polygon 65,536 + k to k. Checked: two shots decode with no invalid ID; the report counts
// every polygon; links name polygons above 65,535 and their analytic F matches the f64 twin
// evaluated for the polygon they name (1e-5 absolute or 1e-3 relative, as in tests/solve.rs),
// which an aliased ID would not (its twin would be another quad's).
#[test]
fn more_than_65536_polygons_solve_with_valid_ids() {
    let n = 265usize;
    let a = 0.01;
    let mut polys = Vec::with_capacity(n * n + 1);
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (i as f64 * a, j as f64 * a);
            polys.push(quad(
                [
                    [x, y, 0.0],
                    [x + a, y, 0.0],
                    [x + a, y + a, 0.0],
                    [x, y + a, 0.0],
                ],
                0.5,
                0.0,
                0,
            ));
        }
    }
    let mid = 0.5 * n as f64 * a;
    polys.push(square([mid, mid, 1.0], 1.0, false, 0.0, 1.0, 1));
    let count = polys.len();
    assert!(count > 70_000);
    let scene = Scene::from_polygons("grid", polys, vec!["floor".into(), "light".into()]);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.patch_size = 1.0;
    s.hierarchy.shooter_size = 10.0;
    s.shots = Some(2);
    let gpu = gpu();
    let mut solver = new_solver(&gpu, &scene, &s);
    assert_eq!(solver.hierarchy.max_depth(), 0);
    let rec = solver.step().unwrap().unwrap().clone();
    assert_eq!(rec.polygon, count - 1, "the light shoots first");
    assert_eq!(rec.decode.invalid, 0);
    let light = scene.polygons[count - 1].corners;
    let (mut high, mut err) = (0usize, ErrStats::default());
    for l in solver.last_links() {
        let p = &scene.polygons[l.polygon];
        let twin = point_to_polygon(l.node.centre(p), p.normal, &light).max(0.0);
        err.add(l.analytic_ff, twin, 1e-2);
        assert!(
            (l.analytic_ff - twin).abs() <= 1e-5 || (l.analytic_ff - twin).abs() <= 1e-3 * twin,
            "polygon {}: gpu {} twin {twin}",
            l.polygon,
            l.analytic_ff
        );
        if l.polygon > 65_535 {
            high += 1;
        }
    }
    let links = solver.last_links().len();
    let rec2 = solver.step().unwrap().unwrap().clone();
    assert_eq!(rec2.decode.invalid, 0);
    solver.finish();
    let report = Report::new(&gpu.name, 0, &solver);
    assert_finite_report(&report);
    assert_eq!(report.scene.polygons, count);
    assert_eq!(report.shots, 2);
    assert!(high > 1000, "only {high} links to polygons above 65,535");
    eprintln!(
        "| {count} polygons | valid IDs, F = twin | {links} links ({high} to polygons > 65,535), invalid 0, max abs err {:.1e} | 2 | |",
        err.max_abs
    );
    assert_clean(&gpu);
}

// The ID encoding's limits as settings: a max level beyond node::MAX_LEVEL (12) is refused
// with an error naming the option and the limit; a scene whose hierarchy would exceed
// hierarchy::MAX_NODES (five polygons at depth 12: 5 x 22.4 M nodes = 112 M) is refused
// before anything is allocated (the counting allocator below sees no request of even 1 % of
// the 9 GB it would need on this thread).
#[test]
fn id_limits_are_clear_errors() {
    use miprad::radiosity::hierarchy::MAX_NODES;
    use miprad::radiosity::node::{tree_size, MAX_LEVEL, MAX_POLYGONS};
    assert_eq!(MAX_LEVEL, 12);
    assert_eq!(MAX_POLYGONS as f32 as usize, MAX_POLYGONS);
    assert_eq!((MAX_POLYGONS + 1) as f32 as usize, MAX_POLYGONS + 1);
    // position < 4^12 = 2^24 and polygon + 1 <= 2^24: both exact in f32.
    assert_eq!(NodeId::new(MAX_LEVEL, 4095, 4095).position(), (1 << 24) - 1);

    let scene = parallel_squares(0.5);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.max_level = 13;
    let e = Hierarchy::new(&scene, &s.hierarchy)
        .unwrap_err()
        .to_string();
    eprintln!("| max level 13 | clear error | {e} | | |");
    assert!(
        e.contains("--max-level") && e.contains("13") && e.contains("12"),
        "{e}"
    );
    assert!(miprad::run::solve(&gpu(), &scene, &s, |_| {}).is_err());

    let polys: Vec<Polygon> = (0..5)
        .map(|k| {
            let z = k as f64;
            quad(
                [[0., 0., z], [1., 0., z], [1., 1., z], [0., 1., z]],
                0.5,
                1.0,
                0,
            )
        })
        .collect();
    let scene = Scene::from_polygons("deep", polys, vec!["all".into()]);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.hierarchy.max_level = 12;
    s.hierarchy.patch_size = 1e-6;
    assert!(5 * tree_size(12) > MAX_NODES);
    LARGEST.with(|l| l.set(0));
    let t = Instant::now();
    let e = Hierarchy::new(&scene, &s.hierarchy)
        .unwrap_err()
        .to_string();
    let largest = LARGEST.with(|l| l.get());
    eprintln!(
        "| 5 polygons at depth 12 ({} nodes) | clear error before allocating | {e}; largest allocation {largest} B, {:.1} ms | | |",
        5 * tree_size(12),
        t.elapsed().as_secs_f64() * 1e3
    );
    assert!(
        e.contains("--patch-size") && e.contains(&MAX_NODES.to_string()),
        "{e}"
    );
    assert!(largest < MAX_NODES * 80 / 100, "allocated {largest} bytes");
}

thread_local! {
    /// The largest single allocation request made by this thread, for
    /// `id_limits_are_clear_errors` (per thread, so tests running beside it do not count).
    static LARGEST: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn note_size(size: usize) {
    // try_with: the allocator may run while a thread's locals are torn down.
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

struct CountingAllocator;

// SAFETY: forwards to the system allocator unchanged; only records sizes.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        note_size(layout.size());
        std::alloc::System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        std::alloc::System.dealloc(ptr, layout)
    }
    unsafe fn alloc_zeroed(&self, layout: std::alloc::Layout) -> *mut u8 {
        note_size(layout.size());
        std::alloc::System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new: usize) -> *mut u8 {
        note_size(new);
        std::alloc::System.realloc(ptr, layout, new)
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// A scene of MAX_POLYGONS + 1 polygons is refused with an ID-limit error. Building it takes
// ~3 GB (16.8 M polygons of ~190 bytes), hence ignored by default.
#[test]
#[ignore = "needs ~3 GB of memory"]
fn more_polygons_than_the_id_encoding_holds_is_a_clear_error() {
    use miprad::radiosity::node::MAX_POLYGONS;
    let p = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
        0.5,
        1.0,
        0,
    );
    let scene = Scene::from_polygons("many", vec![p; MAX_POLYGONS + 1], vec!["all".into()]);
    let s = settings(&scene, Variant::HybridClamp);
    let e = Hierarchy::new(&scene, &s.hierarchy)
        .unwrap_err()
        .to_string();
    eprintln!("| {} polygons | clear error | {e} | | |", MAX_POLYGONS + 1);
    assert!(
        e.contains("ID encoding") && e.contains(&MAX_POLYGONS.to_string()),
        "{e}"
    );
}

// Node counts up to the encoding's limit: a unit receiver at the deepest level, 12 (22.4 M
// nodes, ~2 GB of hierarchy and decode scratch), under a 0.01 shooter 0.03 above it, with LOD
// bias -16 so pixels sample the finest level: level-12 nodes are 2.4e-4 wide, about a pixel
// from there at R 256. Node positions reach 4^12 - 1 = 2^24 - 1, the last f32-exact integer.
// Checked: no invalid ID, links at level 12, and each link's F matches the twin at the centre
// of the node its ID names, to the shader's f32 error (1e-4 relative or 1e-7 absolute,
// whichever is larger); for most links the twin at a neighbouring node differs by more than
// twice that, so a position off by one in x or y would fail.
#[test]
fn the_deepest_level_decodes_exact_ids() {
    use miprad::radiosity::node::MAX_LEVEL;
    let receiver = square([0.5, 0.5, 0.0], 1.0, true, 0.5, 0.0, 0);
    let shooter = square([0.5, 0.5, 0.03], 0.01, false, 0.0, 1.0, 1);
    let scene = Scene::from_polygons(
        "deep",
        vec![receiver, shooter],
        vec!["receiver".into(), "shooter".into()],
    );
    let mut s = settings(&scene, Variant::Analytic);
    s.hierarchy.max_level = MAX_LEVEL;
    s.hierarchy.patch_size = 1e-4;
    s.lod_bias = -16.0;
    let gpu = gpu();
    let t = Instant::now();
    let shot = root_shot(&scene, 1, 256);
    let (h, links) = render_links(&gpu, &scene, &s, &shot);
    assert_eq!(h.depth(0), MAX_LEVEL);
    let p = &scene.polygons[0];
    let (mut deepest, mut telling, mut err) = (0usize, 0usize, ErrStats::default());
    let mut max_position = 0;
    for l in links.iter().filter(|l| l.polygon == 0) {
        let twin = point_to_polygon(l.node.centre(p), p.normal, &shot.corners);
        err.add(l.analytic_ff, twin, 1e-3);
        if l.node.level == MAX_LEVEL {
            deepest += 1;
            max_position = max_position.max(l.node.position());
            // f32: 1e-4 relative near the shooter, ~3e-8 absolute far from it.
            let tol = (1e-4 * twin).max(1e-7);
            assert!(
                (l.analytic_ff - twin).abs() <= tol,
                "node {:?}: gpu {} twin {twin}",
                l.node,
                l.analytic_ff
            );
            // Does this link tell its node from the neighbours in x and y?
            let n = (1u32 << MAX_LEVEL) - 1;
            let nx = NodeId::new(
                MAX_LEVEL,
                if l.node.x < n {
                    l.node.x + 1
                } else {
                    l.node.x - 1
                },
                l.node.y,
            );
            let ny = NodeId::new(
                MAX_LEVEL,
                l.node.x,
                if l.node.y < n {
                    l.node.y + 1
                } else {
                    l.node.y - 1
                },
            );
            let apart = |m: NodeId| {
                (point_to_polygon(m.centre(p), p.normal, &shot.corners) - twin).abs() > 2.0 * tol
            };
            if apart(nx) && apart(ny) {
                telling += 1;
            }
        }
    }
    eprintln!(
        "| receiver at depth 12 ({} nodes) | exact IDs | {deepest} level-12 links ({telling} telling their node from its neighbours; largest position {max_position}), max rel F err {:.1e}, invalid 0 | 1 shot, {:.1} s | |",
        h.node_count(),
        err.max_rel,
        t.elapsed().as_secs_f64()
    );
    assert!(
        telling > 10_000,
        "only {telling} of {deepest} level-12 links tell their node apart"
    );
    assert_clean(&gpu);
}

// ---------------------------------------------------------------------------------------------
// Error tables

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
            {
                let floor = quad(
                    [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
                    0.0,
                    1.0,
                    0,
                );
                let wall = quad(
                    [[0., 0., -0.3], [0., 0., 0.7], [1., 0., 0.7], [1., 0., -0.3]],
                    0.5,
                    0.0,
                    1,
                );
                Scene::from_polygons("horizon", vec![floor, wall], vec!["e".into(), "r".into()])
            },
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
// and with the table, on the oracles' configurations.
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

    // The form factor with the exact angles and with the table, on the oracles.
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
