//! Solver tests without a device: the solver drives a [`FakeHemicube`] whose hand-painted
//! grids link chosen nodes with chosen analytic form factors, so every update, residual and
//! stop is known in closed form. Values are powers of two where possible, so most comparisons
//! are exact.

use super::*;
use crate::radiosity::fake::{pixel, FakeHemicube, Grid, RequestLog};
use crate::radiosity::node::NodeId;
use crate::scene::Polygon;
use glam::DVec3;

/// Hemicube resolution of every shot (`min_res = max_res`), the smallest the settings allow.
const R: u32 = 8;

fn quad(c: [[f64; 3]; 4], rho: Rgb, e: Rgb) -> Polygon {
    let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
    Polygon::new(&c, rho, e, 0)
}

/// Polygon 0: a unit square at z = 1 facing down; polygon 1: a unit square at z = 0 facing up.
fn facing_squares(rho0: Rgb, e0: Rgb, rho1: Rgb) -> Scene {
    Scene::from_polygons(
        "facing",
        vec![
            quad(
                [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
                rho0,
                e0,
            ),
            quad(
                [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
                rho1,
                [0.0; 3],
            ),
        ],
        vec!["o".into()],
    )
}

/// Analytic links (the form factor is the pixel's `a` exactly), fixed R, and a patch size of
/// `patch_size` with shooters as small as the hierarchy allows.
fn settings(scene: &Scene, patch_size: f64) -> SolveSettings {
    let mut s = SolveSettings::for_scene(scene);
    s.hierarchy.patch_size = patch_size;
    s.hierarchy.shooter_size = 0.0;
    s.variant = Variant::Analytic;
    s.max_res = R;
    s.min_res = R;
    // The paper's method: plain shooting, form factors as painted (closure has its own tests).
    s.accel = Acceleration::Plain;
    s.closure = false;
    s
}

/// A fake that shows, for a shot of polygon `p`, the root of polygon `1 - p` in every pixel
/// with analytic form factor `ff`: two facing squares passing power back and forth.
fn ping_pong(ff: f32) -> FakeHemicube<'static> {
    FakeHemicube::from_fn(R, move |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        g.fill_all(pixel(1 - shot.polygon, NodeId::ROOT, ff));
        g
    })
}

fn make_solver<'s>(
    scene: &'s Scene,
    settings: SolveSettings,
    fake: FakeHemicube<'static>,
) -> (Solver<'s, FakeHemicube<'static>>, RequestLog) {
    let log = fake.log();
    let hierarchy = Hierarchy::new(scene, &settings.hierarchy).unwrap();
    (Solver::new(scene, hierarchy, fake, settings).unwrap(), log)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn one_shot_adds_rho_db_f_to_each_link_and_clears_the_shooter() {
    // Emission and reflectance differ per channel, so a channel mix-up shows.
    let e = [1.0, 2.0, 4.0];
    let rho = [0.5, 0.25, 0.75];
    let scene = facing_squares([0.0; 3], e, rho);
    // Patch 1/2: both squares get depth 1; shooter size 0: the shooter descends to a quarter.
    let s = settings(&scene, 0.5);
    let (a, b) = (NodeId::new(1, 0, 0), NodeId::new(1, 1, 1));
    let fake = FakeHemicube::from_fn(R, move |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        g.fill(0..R, 0..R / 2, pixel(1, a, 0.25));
        g.fill(0..R, R / 2..R, pixel(1, b, 0.125));
        g
    });
    let (mut solver, log) = make_solver(&scene, s, fake);
    assert_eq!(solver.hierarchy.depth(1), 1);
    let record = solver.step().unwrap().unwrap().clone();

    // The four quarters of the emitter have equal power; the first one is chosen.
    let shooter = NodeId::new(1, 0, 0);
    assert_eq!((record.polygon, record.level, record.res), (0, 1, R));
    assert_eq!(record.power, [0.25, 0.5, 1.0]);
    assert_eq!(record.links, 2);
    let shots = log.shots();
    assert_eq!(shots.len(), 1);
    let shot = &shots[0];
    assert_eq!((shot.polygon, shot.node, shot.res), (0, shooter, R));
    assert_eq!(shot.area, 0.25);
    assert_eq!(shot.centre, DVec3::new(0.25, 0.25, 1.0));
    assert_eq!(shot.normal, DVec3::new(0.0, 0.0, -1.0));
    // Leave-out is on by default: the shot was culled.
    assert!(log.requests()[0].culling.is_some());

    // dI = rho * dB * F per channel, dB = E.
    for (node, f) in [(a, 0.25), (b, 0.125)] {
        let expected: Rgb = std::array::from_fn(|k| rho[k] * e[k] * f);
        assert_eq!(solver.hierarchy.unpushed(1, node), expected, "{node:?}");
    }
    for node in [NodeId::new(1, 1, 0), NodeId::new(1, 0, 1), NodeId::ROOT] {
        assert_eq!(solver.hierarchy.unpushed(1, node), [0.0; 3]);
    }
    // The same rule over the links as the decode reported them.
    for l in solver.last_links() {
        let d = solver.hierarchy.unpushed(l.polygon, l.node);
        for k in 0..3 {
            assert_eq!(d[k], rho[k] * e[k] * l.form_factor);
        }
    }

    // The shooter's unshot radiosity is gone; the other three quarters keep E.
    assert_eq!(solver.hierarchy.unshot(0, shooter), [0.0; 3]);
    for node in [
        NodeId::new(1, 1, 0),
        NodeId::new(1, 0, 1),
        NodeId::new(1, 1, 1),
    ] {
        assert_eq!(solver.hierarchy.unshot(0, node), e);
    }
    assert_eq!(solver.hierarchy.polygon_unshot_power(0), [0.75, 1.5, 3.0]);
    // Unshot over emitted: 3/4 of the emitter's 7, plus what the receiver got, area 1/4 each:
    // 1/4 (0.125 + 0.125 + 0.75) + 1/4 (0.0625 + 0.0625 + 0.375) = 0.375.
    assert!(close(record.unshot_fraction, (5.25 + 0.375) / 7.0, 1e-14));
}

#[test]
fn links_with_no_form_factor_or_to_black_polygons_change_nothing() {
    let scene = Scene::from_polygons(
        "black",
        vec![
            quad(
                [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
                [0.0; 3],
                [1.0; 3],
            ),
            quad(
                [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
                [0.5; 3],
                [0.0; 3],
            ),
            // Neither emits nor reflects.
            quad(
                [[2., 0., 0.], [3., 0., 0.], [3., 1., 0.], [2., 1., 0.]],
                [0.0; 3],
                [0.0; 3],
            ),
        ],
        vec!["o".into()],
    );
    let fake = FakeHemicube::from_fn(R, |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        // A negative analytic value (the receiver's back) counts as 0.
        g.fill(0..R, 0..R / 2, pixel(1, NodeId::ROOT, -0.5));
        g.fill(0..R, R / 2..R, pixel(2, NodeId::ROOT, 0.5));
        g
    });
    let (mut solver, _) = make_solver(&scene, settings(&scene, 2.0), fake);
    solver.step().unwrap().unwrap();
    assert_eq!(solver.last_links().len(), 2);
    assert_eq!(solver.hierarchy.unpushed(1, NodeId::ROOT), [0.0; 3]);
    assert_eq!(solver.hierarchy.unpushed(2, NodeId::ROOT), [0.0; 3]);
    assert_eq!(solver.hierarchy.reflected_power(), [0.0; 3]);
    assert_eq!(solver.left_out.updates_skipped, 1);
    // Nothing was received, the emitter has shot: nothing is left.
    assert!(solver.done());
    assert!(solver.step().unwrap().is_none());
}

#[test]
fn overshooting_sends_the_ambient_share_ahead_and_leaves_it_as_debt() {
    // Emitter rho 1/2 (it must reflect to overshoot), receiver rho 1/4, unit areas, depth 0.
    let scene = facing_squares([0.5; 3], [1.0; 3], [0.25; 3]);
    let mut s = settings(&scene, 2.0);
    s.accel = Acceleration::Overshoot;
    let (mut solver, _) = make_solver(&scene, s, ping_pong(0.5));

    // Shot 1, the emitter: unshot 1 over total area 2, mean rho (1/2 + 1/4) / 2 = 3/8, so the
    // ambient unshot radiosity is 1 / 2 / (1 - 3/8) = 0.8; the emitter sends 1 + 0.5 * 0.8 and
    // keeps -0.4.
    solver.step().unwrap().unwrap();
    let sent = 1.0 + 0.5 * 0.8;
    for k in 0..3 {
        assert!(close(
            solver.hierarchy.unshot(0, NodeId::ROOT)[k],
            -0.4,
            1e-15
        ));
        assert!(close(
            solver.hierarchy.polygon_unshot_power(0)[k],
            -0.4,
            1e-15
        ));
        assert!(close(
            solver.hierarchy.unpushed(1, NodeId::ROOT)[k],
            0.25 * sent * 0.5,
            1e-15
        ));
    }
    // Shot 2, the receiver (0.175 against a debt of 0.4, ranked at 1/16 of it): the scene's
    // unshot power is negative, so there is no ambient share to send ahead.
    let r = solver.step().unwrap().unwrap();
    assert_eq!(r.polygon, 1);
    assert_eq!(solver.hierarchy.unshot(1, NodeId::ROOT), [0.0; 3]);
    let back = 0.5 * (0.25 * sent * 0.5) * 0.5;
    // Shot 3, the emitter in debt, -0.4 + 0.04375: a negative shooter shoots exactly what it
    // holds and is left with nothing.
    let r = solver.step().unwrap().unwrap();
    assert_eq!(r.polygon, 0);
    for k in 0..3 {
        assert!(close(r.power[k], -0.4 + back, 1e-15));
    }
    assert_eq!(solver.hierarchy.unshot(0, NodeId::ROOT), [0.0; 3]);
    for k in 0..3 {
        let d = solver.hierarchy.unpushed(1, NodeId::ROOT)[k];
        assert!(close(d, 0.25 * (-0.4 + back) * 0.5, 1e-15), "{d}");
    }
}

#[test]
fn relaxation_sends_omega_db_and_leaves_one_minus_omega_db() {
    // Reflectance 0.9 in channels 0 and 2, 0.5 in channel 1; every shot lands entirely on the
    // other square (F = 1, equal areas), so the returned fraction of a shot is rho.
    let rho = [0.9, 0.5, 0.9];
    let scene = facing_squares(rho, [1.0; 3], rho);
    let mut s = settings(&scene, 2.0);
    s.accel = Acceleration::Relax;
    let (mut solver, _) = make_solver(&scene, s, ping_pong(1.0));
    // Before the first shot there is no estimate: omega = 1, nothing left behind.
    assert_eq!(solver.relaxation(), [1.0; 3]);
    solver.step().unwrap().unwrap();
    assert_eq!(solver.hierarchy.unshot(0, NodeId::ROOT), [0.0; 3]);
    assert_eq!(solver.hierarchy.unpushed(1, NodeId::ROOT), rho);

    // mu = 0.9: omega = 1 + 0.9 (2 / (1 + sqrt(1 - 0.81)) - 1). mu = 0.5 is below the
    // stiffness threshold 0.85: omega = 1.
    let omega = 1.0 + 0.9 * (2.0 / (1.0 + 0.19f64.sqrt()) - 1.0);
    let expected = [omega, 1.0, omega];
    let got = solver.relaxation();
    for k in 0..3 {
        assert!(close(got[k], expected[k], 1e-14), "{got:?}");
    }
    // Shot 2, the receiver with dB = rho: it sends omega dB and keeps (1 - omega) dB.
    let r = solver.step().unwrap().unwrap();
    assert_eq!(r.polygon, 1);
    let left = solver.hierarchy.unshot(1, NodeId::ROOT);
    let back = solver.hierarchy.unpushed(0, NodeId::ROOT);
    for k in 0..3 {
        assert!(
            close(left[k], (1.0 - expected[k]) * rho[k], 1e-15),
            "{left:?}"
        );
        assert!(
            close(back[k], rho[k] * expected[k] * rho[k], 1e-15),
            "{back:?}"
        );
    }
    assert_eq!(left[1], 0.0);
    assert!(left[0] < 0.0);
}

/// Shots taken by `run` on two facing squares of reflectance `rho` exchanging everything
/// (F = 1): after n shots the unshot fraction is `rho^n`.
fn shots_run(rho: f64, shots: Option<usize>, until: Option<f64>) -> usize {
    let scene = facing_squares([rho; 3], [1.0; 3], [rho; 3]);
    let mut s = settings(&scene, 2.0);
    s.shots = shots;
    s.until = until;
    let (mut solver, log) = make_solver(&scene, s, ping_pong(1.0));
    let mut seen = 0;
    solver.run(|_| seen += 1).unwrap();
    assert_eq!(seen, solver.history.len());
    assert_eq!(log.len(), solver.history.len());
    solver.history.len()
}

#[test]
fn the_stop_rules_stop_when_they_say() {
    // rho = 1/2: the unshot fraction after n shots is exactly 2^-n.
    let scene = facing_squares([0.5; 3], [1.0; 3], [0.5; 3]);
    let mut s = settings(&scene, 2.0);
    s.shots = Some(5);
    let (mut solver, _) = make_solver(&scene, s, ping_pong(1.0));
    solver.run(|_| {}).unwrap();
    let fractions: Vec<f64> = solver.history.iter().map(|r| r.unshot_fraction).collect();
    assert_eq!(fractions, vec![0.5, 0.25, 0.125, 0.0625, 0.03125]);

    // `shots` alone: exactly that many (until is then 0).
    assert_eq!(shots_run(0.5, Some(3), None), 3);
    // `until` alone: the first shot at or below it: 2^-4 <= 0.1 < 2^-3; 2^-3 itself stops.
    assert_eq!(shots_run(0.5, None, Some(0.1)), 4);
    assert_eq!(shots_run(0.5, None, Some(0.125)), 3);
    // Both: whichever comes first.
    assert_eq!(shots_run(0.5, Some(10), Some(0.1)), 4);
    assert_eq!(shots_run(0.5, Some(2), Some(0.1)), 2);
    // Neither: the estimated error |U| / (1 - mu) / T at most 0.4 %, with mu = rho and, after
    // n shots, U = rho^n and T = (1 - rho^(n+1)) / (1 - rho): rho^n / (1 - rho^(n+1)) <= t,
    // i.e. rho^n <= t / (1 + t rho), t = 0.004. rho = 1/2: 2^-n <= 0.003992, n = 8.
    assert_eq!(SolveSettings::DEFAULT_TOLERANCE, 0.004);
    assert_eq!(shots_run(0.5, None, None), 8);
    // rho = 0.998: n >= ln(0.004 / 1.003992) / ln(0.998) = 2759.96, so 2,760 shots.
    assert_eq!(shots_run(0.998, None, None), 2760);
    // `until` alone has no 2,000-shot limit: 0.998^n <= 0.01 first at
    // n = ceil(ln 0.01 / ln 0.998) = ceil(2300.3) = 2301.
    assert_eq!(shots_run(0.998, None, Some(0.01)), 2301);
    // A stop by `shots` still ends early when nothing is left: a black receiver.
    let scene = facing_squares([0.0; 3], [1.0; 3], [0.0; 3]);
    let mut s = settings(&scene, 2.0);
    s.shots = Some(5);
    let (mut solver, _) = make_solver(&scene, s, ping_pong(1.0));
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.history.len(), 1);
}

#[test]
fn until_counts_the_debts_that_a_polygon_sum_cancels() {
    // Overshooting, depth 1: a shot from quadrant i (x + 2 y) lands on the other square's
    // quadrant i + 1 (mod 4), so the debt an overshoot leaves on quadrant i of a square and
    // the fresh power that reaches it two shots later, on quadrant i + 2, sit apart and
    // cancel only in the polygon's sum. `until` stops only once the magnitudes per leaf are
    // under it, which this scene reaches after the per-polygon count.
    let scene = facing_squares([0.5; 3], [1.0; 3], [0.5; 3]);
    let mut s = settings(&scene, 0.5);
    s.accel = Acceleration::Overshoot;
    // Early, while fresh power and debts both remain (later only debts are left).
    let until = 0.125;
    s.until = Some(until);
    let fake = FakeHemicube::from_fn(R, |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        let i = if shot.node.level > 0 {
            (shot.node.x + 2 * shot.node.y + 1) % 4
        } else {
            0
        };
        g.fill_all(pixel(1 - shot.polygon, NodeId::new(1, i % 2, i / 2), 1.0));
        g
    });
    let (mut solver, _) = make_solver(&scene, s, fake);
    let mut polygon_first = None;
    while !solver.done() {
        solver.step().unwrap().unwrap();
        let per_polygon = solver.hierarchy.unshot_power_abs() / solver.emitted;
        if per_polygon <= until && polygon_first.is_none() {
            polygon_first = Some(solver.history.len());
        }
        assert!(solver.history.len() < 1000);
    }
    assert_eq!(solver.stop_reason(), Some(StopReason::Until));
    let per_leaf = solver.hierarchy.leaf_unshot_magnitude().iter().sum::<f64>() / solver.emitted;
    assert!(per_leaf <= until, "{per_leaf}");
    assert!(close(solver.unshot_fraction(), per_leaf, 1e-12));
    let first = polygon_first.unwrap();
    assert!(
        first < solver.history.len(),
        "per polygon first at {first}, stopped at {}",
        solver.history.len()
    );
}

#[test]
fn resolution_follows_power_and_a_finer_split_does_not_coarsen_it() {
    // R = R_max sqrt(P / P_1 * share) * split, clamped to [min, max]: the emitter's shot at
    // R_max, the receiver's with a quarter of its power (rho 1/4, F = 1, equal areas; mu =
    // 1/4, so share = 1) at half of it; shooters split twice as fine as the default double
    // that, twice as coarse leave it.
    let scene = facing_squares([0.25; 3], [1.0; 3], [0.25; 3]);
    let default_size = scene.diagonal() / HierarchySettings::SHOOTERS_PER_DIAGONAL;
    for (size, expected) in [
        (default_size, 32),
        (0.5 * default_size, 64),
        (2.0 * default_size, 32),
        (0.25 * default_size, 64),
    ] {
        let mut s = settings(&scene, 2.0);
        s.hierarchy.shooter_size = size;
        s.max_res = 64;
        s.min_res = 8;
        let fake = FakeHemicube::from_fn(64, |shot: &Shot| {
            let mut g = Grid::new(shot.res);
            g.fill_all(pixel(1 - shot.polygon, NodeId::ROOT, 1.0));
            g
        });
        let (mut solver, log) = make_solver(&scene, s, fake);
        solver.step().unwrap().unwrap();
        solver.step().unwrap().unwrap();
        let res: Vec<u32> = solver.history.iter().map(|r| r.res).collect();
        assert_eq!(res, vec![64, expected], "shooter size {size}");
        assert_eq!(log.len(), 2);
    }
}

#[test]
fn greedy_choice_shoots_the_highest_unshot_power_first() {
    // Three emitters, all black: power A E (channels summed) is 3 for the unit square, 1.5 for
    // the small bright one (the highest radiosity, E = 2) and 6 for the large dim one.
    let flat = |x0: f64, side: f64, e: f64| {
        quad(
            [
                [x0, 0., 0.],
                [x0 + side, 0., 0.],
                [x0 + side, side, 0.],
                [x0, side, 0.],
            ],
            [0.0; 3],
            [e; 3],
        )
    };
    let scene = Scene::from_polygons(
        "three",
        vec![
            flat(0.0, 1.0, 1.0),
            flat(2.0, 0.5, 2.0),
            flat(3.0, 2.0, 0.5),
        ],
        vec!["o".into()],
    );
    let mut s = settings(&scene, 10.0);
    // R between 8 and 64, growing with power: R^2 proportional to it.
    s.max_res = 64;
    s.min_res = 8;
    s.hierarchy.leave_out = false;
    let fake = FakeHemicube::from_fn(64, |shot: &Shot| Grid::new(shot.res));
    let (mut solver, log) = make_solver(&scene, s.clone(), fake);
    solver.run(|_| {}).unwrap();
    let order: Vec<usize> = solver.history.iter().map(|r| r.polygon).collect();
    assert_eq!(order, vec![2, 0, 1]);
    let powers: Vec<Rgb> = solver.history.iter().map(|r| r.power).collect();
    assert_eq!(powers, vec![[2.0; 3], [1.0; 3], [0.5; 3]]);
    // 64 for the strongest; 64 sqrt(3/6) = 45.3, rounded to the even 46; 64 sqrt(1.5/6) = 32.
    let res: Vec<u32> = log.shots().iter().map(|s| s.res).collect();
    assert_eq!(res, vec![64, 46, 32]);
    // Without leave-out every shot renders everything.
    assert!(log.requests().iter().all(|r| r.culling.is_none()));

    // A backend that cannot render the largest R is refused up front.
    let small = FakeHemicube::from_fn(32, |shot: &Shot| Grid::new(shot.res));
    let hierarchy = Hierarchy::new(&scene, &s.hierarchy).unwrap();
    assert!(Solver::new(&scene, hierarchy, small, s).is_err());
}

/// A fake that shows, for a shot of polygon `p`, the root of polygon `1 - p` on the top face's
/// rows `0..rows` only (the rest sees nothing), with analytic form factor `ff`.
fn partial_view(rows: u32, ff: f32) -> FakeHemicube<'static> {
    FakeHemicube::from_fn(R, move |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        g.fill(
            0..shot.res,
            0..rows,
            pixel(1 - shot.polygon, NodeId::ROOT, ff),
        );
        g
    })
}

#[test]
fn closure_delivers_the_larger_of_links_and_coverage_and_keeps_the_balance() {
    // Half the top face painted (rows 0..R/2): the covered fraction is those pixels' delta form
    // factors over the whole hemicube's, computed here from the delta table itself (0.277).
    let deltas = crate::radiosity::hemicube::delta_form_factors(R);
    let total: f64 = deltas.iter().map(|&d| f64::from(d)).sum();
    let r = R as usize;
    let painted: f64 = (0..r / 2)
        .flat_map(|y| (0..r).map(move |x| y * 3 * r + x))
        .map(|i| f64::from(deltas[i]))
        .sum();
    let covered = painted / total;
    assert!(covered > 0.2 && covered < 0.3, "{covered}");
    let rho = [0.5, 0.25, 0.75];
    let scene = facing_squares(rho, [1.0, 2.0, 4.0], rho);
    // (painted analytic value, rows painted, closure) -> the fraction delivered.
    let cases = [
        (0.2, R / 2, true, covered), // links short of the coverage: scaled up to it
        (0.4, R / 2, true, 0.4),     // links above it (a sub-pixel receiver): kept
        (1.5, R, true, 1.0),         // never more than all that was sent
        (0.2, R / 2, false, 0.2),    // the paper's method: the links as they are
    ];
    for (ff, rows, closure, delivered) in cases {
        let covered = if rows == R { 1.0 } else { covered };
        let mut s = settings(&scene, 2.0);
        s.closure = closure;
        s.shots = Some(4);
        let (mut solver, _) = make_solver(&scene, s, partial_view(rows, ff as f32));
        for _ in 0..4 {
            let before: Vec<Rgb> = (0..2)
                .map(|p| solver.hierarchy.unpushed(p, NodeId::ROOT))
                .collect();
            let r = solver.step().unwrap().unwrap().clone();
            let receiver = 1 - r.polygon;
            let got = solver.hierarchy.unpushed(receiver, NodeId::ROOT);
            let rho_r = scene.polygons[receiver].reflectance;
            for k in 0..3 {
                // What the receiver's pending radiosity rose by, as incident power (unit area).
                let incident = (got[k] - before[receiver][k]) / rho_r[k];
                assert!(
                    close(incident, r.received[k], 1e-12),
                    "{incident} vs {}",
                    r.received[k]
                );
                assert!(close(r.received[k], delivered * r.sent[k], 1e-6), "ff {ff}");
                if closure {
                    assert!(
                        (r.sent[k] - r.received[k] - r.escaped[k]).abs() <= 1e-9 * r.sent[k].abs()
                    );
                    assert!(r.escaped[k] <= (1.0 - covered) * r.sent[k] + 1e-12);
                } else {
                    // Escaped: the pixels that saw nothing, independently of the links.
                    assert!(close(r.escaped[k], (1.0 - covered) * r.sent[k], 1e-12));
                }
            }
            assert!(
                close(r.closure_scale, delivered / ff, 1e-6),
                "ff {ff}: {}",
                r.closure_scale
            );
        }
    }
}

#[test]
fn the_default_stop_estimates_the_error_and_the_cap_says_so() {
    // No stop given: the estimate decides (see the_stop_rules_stop_when_they_say), and
    // stop_reason says why; with rho so close to 1 that the estimate needs ~460,000 shots, the
    // 100,000-shot cap ends it, as ShotCap, with an Unconverged warning in the report.
    let scene = facing_squares([0.5; 3], [1.0; 3], [0.5; 3]);
    let (mut solver, _) = make_solver(&scene, settings(&scene, 2.0), ping_pong(1.0));
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.stop_reason(), Some(StopReason::Converged));
    let e = solver.error_estimate();
    assert!(e.iter().all(|&v| v <= 0.01), "{e:?}");
    assert!(close(solver.return_fraction()[0], 0.5, 1e-12));

    let scene = facing_squares([0.99999; 3], [1.0; 3], [0.99999; 3]);
    let (mut solver, _) = make_solver(&scene, settings(&scene, 2.0), ping_pong(1.0));
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.history.len(), SolveSettings::DEFAULT_SHOT_CAP);
    assert_eq!(solver.stop_reason(), Some(StopReason::ShotCap));
    let report = crate::radiosity::report::Report::new("fake", 0, &solver);
    let w: Vec<_> = report.solve_warnings().collect();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].kind, crate::scene::WarningKind::Unconverged);
    assert!(w[0].message.contains("--shots"), "{}", w[0].message);
    assert_eq!(report.stop.reason, Some(StopReason::ShotCap));
    // Asked-for shots are not a cap: no warning.
    let mut s = settings(&scene, 2.0);
    s.shots = Some(10);
    let (mut solver, _) = make_solver(&scene, s, ping_pong(1.0));
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.stop_reason(), Some(StopReason::Shots));
    let report = crate::radiosity::report::Report::new("fake", 0, &solver);
    assert_eq!(report.solve_warnings().count(), 0);
}

#[test]
fn auto_relaxes_stiff_scenes_and_overshoots_the_others() {
    // After the first shot the return fraction is rho (F = 1): at 0.99 (stiff, >= 0.85) auto
    // sends omega dB with the relaxation's omega; at 0.5 it overshoots instead, sending the
    // ambient share rho_i U / A / (1 - mean rho) on top (U the unshot power before the shot).
    for (rho, stiff) in [(0.99, true), (0.5, false)] {
        let scene = facing_squares([rho; 3], [1.0; 3], [rho; 3]);
        let mut s = settings(&scene, 2.0);
        s.accel = Acceleration::Auto;
        let (mut solver, _) = make_solver(&scene, s, ping_pong(1.0));
        solver.step().unwrap();
        let omega = solver.relaxation()[0];
        assert_eq!(omega > 1.0, stiff, "rho {rho}: omega {omega}");
        let db = solver.hierarchy.polygon_unshot_power(1)[0]; // unit area, pending included
        let unshot: f64 = solver.hierarchy.unshot_power()[0];
        let r = solver.step().unwrap().unwrap().clone();
        let expected = if stiff {
            omega * db
        } else {
            db + rho * unshot / 2.0 / (1.0 - rho)
        };
        assert!(
            close(r.sent[0], expected, 1e-12),
            "rho {rho}: sent {} vs {expected}",
            r.sent[0]
        );
    }
}

/// The floor of [`facing_squares`] (depth 2) holds unshot radiosity 1 in its corner quadrant
/// `x, y < 0.5` only, and shoots as one root node. From that quadrant (the shot's power
/// centroid, (0.25, 0.25)) the fake shows nothing, as a pocket under a slab's back would; from
/// anywhere else it shows the ceiling's root in every pixel with F = 1/4.
fn pocket_solver(power_centroid: bool) -> (Solver<'static, FakeHemicube<'static>>, RequestLog) {
    let scene: &'static Scene = Box::leak(Box::new(facing_squares([0.5; 3], [0.0; 3], [0.5; 3])));
    let mut s = settings(scene, 0.25);
    s.hierarchy.shooter_size = 1.0;
    s.hierarchy.strong_fraction = 0.0;
    s.hierarchy.near_fraction = 0.0;
    s.power_centroid = power_centroid;
    let fake = FakeHemicube::from_fn(R, |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        if shot.centre.x >= 0.5 || shot.centre.y >= 0.5 {
            g.fill_all(pixel(0, NodeId::ROOT, 0.25));
        }
        g
    });
    let (mut solver, log) = make_solver(scene, s, fake);
    for (x, y) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
        solver
            .hierarchy
            .add_unpushed(1, NodeId::new(2, x, y), [1.0; 3]);
    }
    (solver, log)
}

#[test]
fn a_shot_that_sees_nothing_from_its_power_centroid_is_taken_again_from_the_node_centre() {
    let (mut solver, log) = pocket_solver(true);
    let record = solver.step().unwrap().unwrap().clone();
    assert_eq!((record.polygon, record.level), (1, 0));
    assert_eq!(solver.recentred_shots(), 1);
    let centres: Vec<DVec3> = log.shots().iter().map(|s| s.centre).collect();
    assert_eq!(centres.len(), 2, "{centres:?}");
    assert!((centres[0] - DVec3::new(0.25, 0.25, 0.0)).length() < 1e-12);
    assert!((centres[1] - DVec3::new(0.5, 0.5, 0.0)).length() < 1e-12);
    // From the centre the shot delivers as painted: the floor's mean unshot radiosity 1/4 over
    // its unit area, times F = 1/4, times the ceiling's reflectance, into the ceiling; none of
    // it escapes.
    let ceiling = solver.hierarchy.object_means(solver.scene)[0].2;
    for ((&sent, &received), &b) in record.sent.iter().zip(&record.received).zip(&ceiling) {
        assert!(close(sent, 0.25, 1e-12), "{:?}", record.sent);
        assert!(close(received, 0.25 * 0.25, 1e-12), "{:?}", record.received);
        assert!(b > 0.0, "{ceiling:?}");
    }
    // The next shot's centroid is not in the pocket (the ceiling's): no second render.
    solver.step().unwrap();
    assert_eq!((log.len(), solver.recentred_shots()), (3, 1));
}

#[test]
fn without_power_centroids_a_shot_is_never_taken_again() {
    let (mut solver, log) = pocket_solver(false);
    solver.step().unwrap();
    assert_eq!((log.len(), solver.recentred_shots()), (1, 0));
}

/// The left-out count of vertices counts what the hemicube draws: a polygon the loader cut is
/// drawn whole, so its pieces count as one outline's vertices, once.
#[test]
fn vertices_left_out_count_cut_polygons_as_drawn_whole() {
    // The emitter facing down at z = 1, a square below it (drawn), and a 4 x 1 strip above the
    // emitter's plane: cut into pieces, culled as one quad.
    let mut polygons = facing_squares([0.5; 3], [1.0; 3], [0.5; 3]).polygons;
    polygons.push(quad(
        [[-2., 0., 2.], [2., 0., 2.], [2., 1., 2.], [-2., 1., 2.]],
        [0.5; 3],
        [0.0; 3],
    ));
    let loaded = Scene::from_polygons("strip", polygons, vec!["o".into()]);
    let scene = loaded.split_elongated(2.0, 0.0);
    let pieces = scene.polygons.len() - 2;
    assert!(pieces >= 2, "the strip is cut ({pieces} pieces)");
    let mut s = settings(&scene, 2.0);
    s.hierarchy.leave_out = true;
    let fake = FakeHemicube::from_fn(R, |shot: &Shot| {
        let mut g = Grid::new(shot.res);
        g.fill(0..R, 0..R, pixel(1, NodeId::ROOT, 0.25));
        g
    });
    let (mut solver, log) = make_solver(&scene, s, fake);
    solver.step().unwrap().unwrap();
    let request = &log.requests()[0];
    assert_eq!(request.shot.polygon, 0);
    let culling = request.culling.as_ref().expect("a culled render");
    // The square is kept, no piece of the strip is.
    assert!(culling.polygons.contains(&1), "{culling:?}");
    assert!((2..2 + pieces as u32).all(|p| !culling.polygons.contains(&p)));
    // Three units of two triangles each: the emitter, the square, the strip whole. Counted
    // piece by piece the strip alone would be `6 * pieces`.
    let total = 3 * 6u64;
    let kept = 6 * (1 + u64::from(culling.polygons.contains(&0)));
    let faces = culling.faces().iter().filter(|&&f| f).count() as u64;
    assert!(faces > 0);
    assert_eq!(solver.left_out.vertices_culled, (total - kept) * faces);
}

/// A 10 x 1 strip cut into ten unit pieces, and a unit square: the runs of pieces that may
/// shoot together cover every polygon once, in order; a run's strip is exactly its pieces'
/// union; the fewest equal runs shorter than the limit along the cut, and none where the
/// strip is not narrower than the limit across it.
#[test]
fn piece_runs_tile_each_cut_polygon_in_the_fewest_runs_under_the_limit() {
    let loaded = Scene::from_polygons(
        "strip",
        vec![
            quad(
                [[0., 0., 0.], [10., 0., 0.], [10., 1., 0.], [0., 1., 0.]],
                [0.5; 3],
                [0.0; 3],
            ),
            quad(
                [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
                [0.5; 3],
                [1.0; 3],
            ),
        ],
        vec!["o".into()],
    );
    let scene = loaded.split_elongated(2.0, 0.0);
    assert_eq!(scene.polygons.len(), 11, "ten pieces and the square");
    let units = scene.draw_units();
    let spans = |runs: &[PieceRun]| -> Vec<(usize, usize)> {
        runs.iter()
            .map(|r| (r.pieces.start, r.pieces.end))
            .collect()
    };
    // Limit 4: at most three unit pieces a run, so ten pieces in four runs, bounds
    // round(10 i / 4).
    let runs = piece_runs(&units, 4.0);
    assert_eq!(spans(&runs), [(0, 3), (3, 5), (5, 8), (8, 10), (10, 11)]);
    for r in &runs[..4] {
        let (a, b) = (r.pieces.start as f64, r.pieces.end as f64);
        let expect = [[a, 0., 0.], [b, 0., 0.], [b, 1., 0.], [a, 1., 0.]];
        for (c, e) in r.corners.iter().zip(expect) {
            assert!((*c - DVec3::from_array(e)).length() < 1e-12, "{r:?}");
        }
        // The strip is the pieces' union: the first piece's corners 0 and 3, the last's 1, 2.
        let (first, last) = (
            &scene.polygons[r.pieces.start],
            &scene.polygons[r.pieces.end - 1],
        );
        assert!((r.corners[0] - first.corners[0]).length() < 1e-12);
        assert!((r.corners[2] - last.corners[2]).length() < 1e-12);
        assert!((r.corners[1] - r.corners[0]).length() < 4.0);
    }
    // A limit above the length: the whole strip in one run, its outline as loaded.
    let runs = piece_runs(&units, 20.0);
    assert_eq!(spans(&runs), [(0, 10), (10, 11)]);
    assert_eq!(runs[0].corners, loaded.polygons[0].corners);
    // Not narrower than the limit across: every piece by itself.
    let runs = piece_runs(&units, 1.0);
    assert_eq!(runs.len(), 11);
    assert!(runs.iter().enumerate().all(|(i, r)| r.pieces == (i..i + 1)));
}

/// An emitting 4 x 1 strip cut into four pieces over a receiving strip cut the same way: the
/// first shot sends the four pieces' power at once from the strip as loaded, and leaves every
/// piece shot; with `whole_cuts` off it sends one piece's.
#[test]
fn a_run_of_pieces_shoots_once_with_their_power_and_leaves_each_piece_shot() {
    let loaded = Scene::from_polygons(
        "strips",
        vec![
            quad(
                [[0., 0., 1.], [0., 1., 1.], [4., 1., 1.], [4., 0., 1.]],
                [0.5; 3],
                [1.0; 3],
            ),
            quad(
                [[0., 0., 0.], [4., 0., 0.], [4., 1., 0.], [0., 1., 0.]],
                [0.5; 3],
                [0.0; 3],
            ),
        ],
        vec!["o".into()],
    );
    let scene = loaded.split_elongated(2.0, 0.0);
    assert_eq!(scene.polygons.len(), 8);
    for whole in [true, false] {
        let mut s = settings(&scene, 2.0);
        s.hierarchy.shooter_size = 10.0;
        // The strip holds all the power: a strong shooter is shot finer, never together.
        s.hierarchy.strong_fraction = 0.0;
        s.whole_cuts = whole;
        // Every pixel links the receiver's first piece with F = 1/4.
        let fake = FakeHemicube::from_fn(R, |shot: &Shot| {
            let mut g = Grid::new(shot.res);
            g.fill_all(pixel(4, NodeId::ROOT, 0.25));
            g
        });
        let (mut solver, log) = make_solver(&scene, s, fake);
        let record = solver.step().unwrap().unwrap().clone();
        let shot = &log.shots()[0];
        let (pieces, area) = if whole { (4, 4.0) } else { (1, 1.0) };
        assert_eq!(record.pieces, pieces);
        assert!(close(shot.area, area, 1e-12), "{}", shot.area);
        assert!(close(record.power[0], area, 1e-12), "{:?}", record.power);
        if whole {
            assert_eq!(shot.corners, loaded.polygons[0].corners);
            let centre = DVec3::new(2.0, 0.5, 1.0);
            assert!((shot.centre - centre).length() < 1e-12, "{}", shot.centre);
        }
        let left: Vec<f64> = (0..4)
            .map(|q| solver.hierarchy.unshot(q, NodeId::ROOT)[0])
            .collect();
        let shot_pieces = left.iter().filter(|&&u| u == 0.0).count();
        assert_eq!(shot_pieces, pieces as usize, "{left:?}");
        assert!(left.iter().all(|&u| u == 0.0 || u == 1.0), "{left:?}");
        // The receiver's piece took rho * dB * F, dB the run's mean unshot radiosity (1).
        solver.hierarchy.push_pull(4);
        let b = solver.hierarchy.unshot(4, NodeId::ROOT)[0];
        assert!(close(b, 0.5 * 0.25, 1e-12), "{b}");
    }
}

/// Two facing unit squares, both emitting `(1, 2, 4)` with reflectance 1/2, drawn `batch`
/// shots at a time by a fake that shows each shot the other square's root with form factor
/// 1/4.
fn two_lamps(batch: usize) -> (Solver<'static, FakeHemicube<'static>>, RequestLog) {
    let mut lit = facing_squares([0.5; 3], [1.0, 2.0, 4.0], [0.5; 3]);
    lit.polygons[1].emission = [1.0, 2.0, 4.0];
    let scene: &'static Scene = Box::leak(Box::new(lit));
    let mut s = settings(scene, 10.0);
    s.batch = batch;
    make_solver(scene, s, ping_pong(0.25).with_batch(batch))
}

#[test]
fn drawing_ahead_chooses_the_next_shot_before_the_last_is_delivered() {
    let e = [1.0, 2.0, 4.0];
    let (mut solver, _) = two_lamps(1);
    solver.settings.draw_ahead = true;
    solver.hemicube = ping_pong(0.25).drawing_ahead();
    // Both lamps weak, as if a shot 64 times stronger than either had come first: only weak
    // shots are drawn ahead of.
    solver.reference_power = Some(7.0 * 64.0 * 2.0);
    let log_ahead = solver.hemicube.log();
    // The first step draws shot 0, then chooses and draws shot 1 (square 0 passed over, not
    // yet shot) before taking shot 0; shot 1, taken next, sends what square 1 holds by then,
    // as one at a time.
    solver.step().unwrap();
    assert_eq!((solver.history.len(), log_ahead.len()), (1, 2));
    // Nothing else to choose while square 1 is in flight: the second step draws nothing.
    solver.step().unwrap();
    assert_eq!((solver.history.len(), log_ahead.len()), (2, 2));
    let p: Vec<Rgb> = solver.history.iter().map(|r| r.power).collect();
    assert_eq!(p, vec![e, e.map(|x| x * 1.125)]);
    solver.hierarchy.push_pull_all();
    assert_eq!(
        solver.hierarchy.unshot(0, NodeId::ROOT),
        e.map(|x| x * 1.125 / 8.0)
    );
    assert_eq!(solver.hierarchy.unshot(1, NodeId::ROOT), [0.0; 3]);
    // To the end: every batch in flight is collected (the fake refuses a second one), and
    // what is chosen when the stop holds is dropped.
    solver.settings.until = Some(1e-3);
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.stop_reason(), Some(StopReason::Until));
    assert!(solver.ahead.is_empty() && solver.pending.is_empty());
}

#[test]
fn nothing_is_drawn_ahead_of_a_shot_with_a_64th_of_the_first_shots_power() {
    let e = [1.0, 2.0, 4.0];
    // The first lamp's shot (7 over the channels) against a first shot's power `reference`:
    // at 1/64 of it or more it is heavy, and the next is chosen only once it is delivered.
    for (reference, ahead) in [
        (None, false),
        (Some(7.0 * 64.0), false),
        (Some(7.0 * 64.5), true),
    ] {
        let (mut solver, _) = two_lamps(1);
        solver.settings.draw_ahead = true;
        solver.hemicube = ping_pong(0.25).drawing_ahead();
        solver.reference_power = reference;
        let log = solver.hemicube.log();
        solver.step().unwrap();
        assert_eq!(log.len(), if ahead { 2 } else { 1 }, "{reference:?}");
        solver.step().unwrap();
        assert_eq!(log.len(), 2, "{reference:?}");
        // Drawn ahead, the second lamp sends what it holds when taken: the same powers.
        let p: Vec<Rgb> = solver.history.iter().map(|r| r.power).collect();
        assert_eq!(p, vec![e, e.map(|x| x * 1.125)], "{reference:?}");
    }
}

#[test]
fn a_batch_of_the_shooters_one_at_a_time_would_take_gives_the_same_answer() {
    let e = [1.0, 2.0, 4.0];
    // One at a time: 0 shoots E, square 1 gets rho E F = E / 8; 1 then shoots E + E / 8.
    let (mut alone, alone_log) = two_lamps(1);
    alone.step().unwrap();
    alone.step().unwrap();
    let p: Vec<Rgb> = alone.history.iter().map(|r| r.power).collect();
    assert_eq!(p, vec![e, e.map(|x| x * 1.125)]);
    // Together: both chosen from the emission alone and drawn in one submission, before the
    // first delivered anything; taken in turn, the second sends what its node holds by then.
    let (mut batch, batch_log) = two_lamps(2);
    batch.step().unwrap();
    assert_eq!((batch.history.len(), batch_log.len()), (1, 2));
    batch.step().unwrap();
    assert_eq!((batch.history.len(), batch_log.len()), (2, 2));
    // The same shooters, the same shots, the same answer, exactly.
    let (a, b) = (alone_log.shots(), batch_log.shots());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (x.polygon, x.node, x.res, x.centre),
            (y.polygon, y.node, y.res, y.centre)
        );
    }
    for (x, y) in alone.history.iter().zip(&batch.history) {
        assert_eq!((x.power, x.sent, x.received), (y.power, y.sent, y.received));
    }
    alone.hierarchy.push_pull_all();
    batch.hierarchy.push_pull_all();
    for q in 0..2 {
        assert_eq!(
            batch.hierarchy.unshot(q, NodeId::ROOT),
            alone.hierarchy.unshot(q, NodeId::ROOT)
        );
        assert_eq!(
            batch.hierarchy.radiosity(q, NodeId::ROOT),
            alone.hierarchy.radiosity(q, NodeId::ROOT)
        );
    }
    // Square 0 keeps a quarter of half of what square 1 sent; square 1 nothing.
    assert_eq!(
        batch.hierarchy.unshot(0, NodeId::ROOT),
        e.map(|x| x * 1.125 / 8.0)
    );
    assert_eq!(batch.hierarchy.unshot(1, NodeId::ROOT), [0.0; 3]);
}

#[test]
fn a_batch_stops_at_the_shots_asked_for_and_never_holds_a_polygon_twice() {
    // Three lamps facing a floor (every shot sees the floor's root): shots 0 1 2 in one batch
    // of 4 (the floor has nothing yet, far below half the first's power), then the floor.
    let flat = |x0: f64, z: f64, up: bool, rho: f64, e: f64| {
        let mut c = [[x0, 0., z], [x0 + 1., 0., z], [x0 + 1., 1., z], [x0, 1., z]];
        if !up {
            c.reverse();
        }
        quad(c, [rho; 3], [e; 3])
    };
    let scene = Scene::from_polygons(
        "lamps",
        vec![
            flat(0.0, 1.0, false, 0.0, 1.0),
            flat(2.0, 1.0, false, 0.0, 1.0),
            flat(4.0, 1.0, false, 0.0, 0.75),
            quad(
                [[0., 0., 0.], [5., 0., 0.], [5., 1., 0.], [0., 1., 0.]],
                [0.5; 3],
                [0.0; 3],
            ),
        ],
        vec!["o".into()],
    );
    let fake = || {
        FakeHemicube::from_fn(R, |shot: &Shot| {
            let mut g = Grid::new(shot.res);
            g.fill_all(pixel(3, NodeId::ROOT, 0.125));
            g
        })
    };
    let mut s = settings(&scene, 10.0);
    s.batch = 4;
    let (mut solver, log) = make_solver(&scene, s.clone(), fake().with_batch(4));
    solver.run(|_| {}).unwrap();
    let polygons: Vec<usize> = solver.history.iter().map(|r| r.polygon).collect();
    assert_eq!(&polygons[..4], &[0, 1, 2, 3]);
    // Each lamp sent its emission, drawn from the same state; the floor then shoots what it
    // got, rho F sum(E) = 0.5 * 0.125 * 2.75 per unit area, over its area 5.
    let p: Vec<f64> = solver.history[..3].iter().map(|r| r.power[0]).collect();
    assert_eq!(p, vec![1.0, 1.0, 0.75]);
    assert_eq!(solver.history[3].power[0], 5.0 * 0.5 * 0.125 * 2.75);
    assert!(log.len() >= 4);
    // Two shots asked for, a batch of up to 4: exactly two taken, two drawn, drawing ahead or
    // not.
    s.shots = Some(2);
    for ahead in [false, true] {
        s.draw_ahead = ahead;
        let fake = if ahead {
            fake().drawing_ahead()
        } else {
            fake()
        };
        let (mut solver, log) = make_solver(&scene, s.clone(), fake.with_batch(4));
        solver.run(|_| {}).unwrap();
        assert_eq!(solver.history.len(), 2);
        assert_eq!(log.len(), 2);
        assert_eq!(solver.stop_reason(), Some(StopReason::Shots));
    }
}
