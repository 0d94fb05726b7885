//! Numerical stability on lavapipe with the validation layer: stiff closed scenes. Closed boxes
//! of uniform reflectance close to 1, where B = E / (1 - rho) and every shot sends back most of
//! what it sends, solved by plain shooting, overshooting and over-relaxation, and the ambient
//! term early in such a solve. Every test states its expected value and why its tolerance is
//! what it is; the figures they print (`--nocapture`) are rows of the tables in
//! `docs/stability.md`.
//!
//! Run: `cargo test --release --test stiff -- --nocapture --test-threads 1` (the timings in the
//! docs come from a single-threaded run; the assertions hold either way).

mod common;

use miprad::radiosity::solver::Acceleration;

use common::*;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::report::Report;
use std::time::Instant;

fn sum3(v: [f64; 3]) -> f64 {
    v[0] + v[1] + v[2]
}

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
    /// Largest relative deviation over all shots of the power identity, uncorrected:
    /// `sum A B + rho / (1 - rho) sum A dB = sum A E / (1 - rho)`.
    identity_dev: f64,
    /// Shots after which unshot power was higher than before.
    rises: usize,
}

/// Which acceleration a stiff solve uses.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Accel {
    Plain,
    Overshoot,
    Relax,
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
    s.accel = match accel {
        Accel::Plain => Acceleration::Plain,
        Accel::Overshoot => Acceleration::Overshoot,
        Accel::Relax => Acceleration::Relax,
    };
    // The bound below is the unclosed method's (the paper's): its `s` is the links' own sum.
    // Its identity needs one form-factor matrix: every shot of a face from the face's centre
    // (the power centroid would move the eye as the face's unshot power shifts).
    s.closure = false;
    s.power_centroid = false;
    let gpu = gpu();
    let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
    let solver = &mut session.solver;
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
    let report = Report::new(&gpu.name, depth, solver);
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
    let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
    let solver = &mut session.solver;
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
