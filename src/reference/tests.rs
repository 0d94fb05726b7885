//! The reference against closed forms, its BVH against brute force, its cache, its error measure.

use super::bvh::{Bvh, Ray};
use super::*;
use crate::radiosity::formfactor::point_to_polygon;
use crate::scene::Polygon;
use glam::DVec3;

const F_C11: f64 = 0.1998248957; // parallel unit squares at gap 1
const F_C14: f64 = 0.2000437761; // perpendicular unit squares sharing an edge

/// A parallelogram `o, o+a, o+a+b, o+b`; its front is along `a x b`.
fn quad(o: DVec3, a: DVec3, b: DVec3, rho: f64, e: f64, object: usize) -> Polygon {
    Polygon::new(&[o, o + a, o + a + b, o + b], [rho; 3], [e; 3], object)
}

fn scene(polygons: Vec<Polygon>) -> Scene {
    let objects = (0..polygons.iter().map(|p| p.object + 1).max().unwrap_or(0))
        .map(|i| format!("o{i}"))
        .collect();
    Scene::from_polygons("test", polygons, objects)
}

fn settings(level: u8, rays: u32) -> ReferenceSettings {
    ReferenceSettings {
        level,
        rays,
        ..ReferenceSettings::default()
    }
}

/// Area-weighted mean radiosity (channel 0) of a polygon.
fn mean(scene: &Scene, r: &Reference, polygon: usize) -> f64 {
    r.radiosity_at(scene, polygon, NodeId::ROOT)[0]
}

/// Receiver (rho) at z = 0 facing up, emitter (E = 1, rho 0) at z = 1 facing down.
fn parallel(rho: f64) -> Vec<Polygon> {
    vec![
        quad(DVec3::ZERO, DVec3::X, DVec3::Y, rho, 0.0, 0),
        quad(DVec3::Z, DVec3::Y, DVec3::X, 0.0, 1.0, 1),
    ]
}

struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn vec(&mut self, s: f64) -> DVec3 {
        DVec3::new(self.unit() - 0.5, self.unit() - 0.5, self.unit() - 0.5) * s
    }
}

/// Brute force, independent of Möller-Trumbore: the ray's plane hit, then a half-plane test
/// per edge. `None` also when the hit is within `margin` of an edge (ambiguous).
fn brute_hit(p: &Polygon, o: DVec3, d: DVec3, margin: f64) -> Option<Option<f64>> {
    let n = p.normal;
    let dn = d.dot(n);
    if dn.abs() < 1e-9 {
        return None;
    }
    let t = n.dot(p.corners[0] - o) / dn;
    let x = o + t * d;
    let k = p.sides as usize;
    let mut inside = true;
    for e in 0..k {
        let (a, b) = (p.corners[e], p.corners[(e + 1) % k]);
        let side = (b - a).cross(x - a).dot(n) / (b - a).length();
        if side.abs() < margin {
            return None;
        }
        inside &= side > 0.0;
    }
    Some(inside.then_some(t))
}

#[test]
fn bvh_matches_brute_force_on_random_rays() {
    let mut rng = Lcg(7);
    let mut polys = Vec::new();
    for i in 0..300 {
        let o = rng.vec(10.0);
        let (a, b) = (rng.vec(2.0), rng.vec(2.0));
        if a.cross(b).length() < 0.1 {
            continue;
        }
        polys.push(if i % 3 == 0 {
            Polygon::new(&[o, o + a, o + b], [0.5; 3], [0.0; 3], 0)
        } else {
            quad(o, a, b, 0.5, 0.0, 0)
        });
    }
    let bvh = Bvh::new(&polys);
    let (mut hits, mut checked) = (0, 0);
    'rays: for _ in 0..3000 {
        let o = rng.vec(12.0);
        let d = rng.vec(2.0);
        let (t0, t1) = (0.0, 8.0);
        let mut best: Option<(f64, usize)> = None;
        let mut all = Vec::new();
        for (i, p) in polys.iter().enumerate() {
            match brute_hit(p, o, d, 1e-7) {
                None => continue 'rays,
                Some(Some(t)) if t > t0 && t < t1 => {
                    all.push(i);
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, i));
                    }
                }
                Some(_) => {}
            }
        }
        checked += 1;
        let ray = Ray::new(o, d);
        let got = bvh.closest(&ray, t0, t1);
        match (best, got) {
            (None, None) => {}
            (Some((t, i)), Some((gt, gi))) => {
                hits += 1;
                assert!((t - gt).abs() < 1e-9 * (1.0 + t), "t {t} vs {gt}");
                assert_eq!(i as u32, gi);
            }
            _ => panic!("brute force {best:?}, BVH {got:?}"),
        }
        assert_eq!(bvh.occluded(&ray, t0, t1, [u32::MAX; 2]), !all.is_empty());
        // Skipping the hit polygons leaves the ray free exactly when they were the only ones.
        if let [a] = all[..] {
            assert!(!bvh.occluded(&ray, t0, t1, [a as u32, u32::MAX]));
        }
        if let [a, b] = all[..] {
            assert!(!bvh.occluded(&ray, t0, t1, [a as u32, b as u32]));
            assert!(bvh.occluded(&ray, t0, t1, [a as u32, u32::MAX]));
        }
    }
    assert!(
        checked > 2500 && hits > 300,
        "checked {checked}, hits {hits}"
    );
}

#[test]
fn hull_candidates_hold_every_blocker() {
    let mut rng = Lcg(11);
    let polys: Vec<_> = (0..60)
        .map(|_| quad(rng.vec(6.0), rng.vec(2.0), rng.vec(2.0), 0.5, 0.0, 0))
        .collect();
    let bvh = Bvh::new(&polys);
    let (mut cleared, mut blocked) = (0, 0);
    for _ in 0..3000 {
        let o = rng.vec(6.0);
        let c = rng.vec(6.0);
        let (a, b) = (rng.vec(0.5), rng.vec(0.5));
        let hull = [o, c, c + a, c + a + b, c + b];
        let skip = [3, u32::MAX];
        let mut candidates = Vec::new();
        bvh.hull_candidates(&hull, 0.0, skip, &mut candidates);
        let clear = candidates.is_empty();
        assert_eq!(clear, !bvh.may_block_hull(&hull, 0.0, skip));
        for _ in 0..8 {
            let target = c + rng.unit() * a + rng.unit() * b;
            let ray = Ray::new(o, target - o);
            let hit = bvh.occluded(&ray, 1e-9, 1.0 - 1e-9, skip);
            assert!(!(clear && hit), "hull cleared but a segment is blocked");
            assert_eq!(
                hit,
                bvh.occluded_among(&ray, 1e-9, 1.0 - 1e-9, &candidates),
                "candidates miss a blocker"
            );
            blocked += usize::from(hit);
        }
        cleared += usize::from(clear);
    }
    assert!(
        cleared > 100 && blocked > 100,
        "cleared {cleared}, blocked {blocked}"
    );
}

/// The receiver quadrature (centre and corners, `(2 M + T) / 3`, at 1 x 1 points) converges as
/// h^4 where the kernel is smooth: the error falls 16x per level and Richardson extrapolation
/// lands on the closed form. Returns the errors (level 2, 3, 4).
fn convergence(polys: Vec<Polygon>, exact: f64, rho: f64) -> [f64; 3] {
    let s = scene(polys);
    [2u8, 3, 4].map(|level| {
        let r = solve(&s, &settings(level, 8)).unwrap();
        mean(&s, &r, 0) / (rho * exact) - 1.0
    })
}

#[test]
fn parallel_squares_match_c11() {
    let e = convergence(parallel(0.5), F_C11, 0.5);
    eprintln!("parallel squares, relative error at levels 2,3,4: {e:?}");
    // The combined rule cancels the midpoint and trapezoid rules' h^2 terms: error ~ C h^4,
    // the ratio per halving 16 up to higher-order terms (measured 16.2).
    for w in e.windows(2) {
        let ratio = w[0] / w[1];
        assert!((15.0..17.5).contains(&ratio), "ratio {ratio} in {e:?}");
    }
    let richardson = (16.0 * e[2] - e[1]) / 15.0;
    assert!(richardson.abs() < 1e-8, "extrapolated error {richardson:e}");
    assert!(e[1].abs() < 1e-5, "{e:?}");
}

#[test]
fn perpendicular_squares_match_c14() {
    let polys = vec![
        quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0.5, 0.0, 0),
        quad(DVec3::ZERO, DVec3::Y, DVec3::Z, 0.0, 1.0, 1),
    ];
    let e = convergence(polys, F_C14, 0.5);
    eprintln!("perpendicular squares, relative error at levels 2,3,4: {e:?}");
    for w in e.windows(2) {
        let ratio = w[0] / w[1];
        assert!((15.0..17.5).contains(&ratio), "ratio {ratio} in {e:?}");
    }
    let richardson = (16.0 * e[2] - e[1]) / 15.0;
    assert!(richardson.abs() < 1e-8, "extrapolated error {richardson:e}");
    assert!(e[1].abs() < 1e-5, "{e:?}");
}

/// The unit cube's six faces, fronts inward.
fn cube(rho: f64, e: [f64; 6]) -> Vec<Polygon> {
    let (x, y, z) = (DVec3::X, DVec3::Y, DVec3::Z);
    vec![
        quad(DVec3::ZERO, x, y, rho, e[0], 0),
        quad(z, y, x, rho, e[1], 1),
        quad(DVec3::ZERO, y, z, rho, e[2], 2),
        quad(x, z, y, rho, e[3], 3),
        quad(DVec3::ZERO, z, x, rho, e[4], 4),
        quad(y, x, z, rho, e[5], 5),
    ]
}

#[test]
fn closed_box_uniform_emission_gives_e_over_one_minus_rho() {
    for rho in [0.5, 0.9] {
        let s = scene(cube(rho, [1.0; 6]));
        let r = solve(&s, &settings(2, 8)).unwrap();
        let exact = 1.0 / (1.0 - rho);
        let worst = r
            .radiosity
            .iter()
            .flatten()
            .flatten()
            .map(|b| (b / exact - 1.0).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "cube rho {rho}: worst |B/B_exact - 1| = {worst:.2e}, max sum F = {:.15}, sweeps {}, residual {:.1e}",
            r.stats.max_form_factor_sum, r.stats.sweeps, r.stats.residual_ratio
        );
        // Point-to-polygon factors from an interior point sum to 1 exactly (the five other faces
        // cover its hemisphere), so only the solve tolerance is left: error <= tol / (1 - rho).
        assert!((r.stats.max_form_factor_sum - 1.0).abs() < 1e-12);
        assert!(worst < 1e-6 / (1.0 - rho), "{worst}");
        assert_eq!(r.stats.rays_cast, 0, "a convex box needs no rays");
    }
}

#[test]
fn closed_box_power_balance_shows_reciprocity_error() {
    // A closed 3 x 0.5 x 1 box, only the ceiling emitting. Exact: sum A B = sum A E / (1 - rho).
    // Point-centre factors are not exactly reciprocal (A_j F(j->i) != A_i F(i->j)); that error
    // shows here and falls with the level (towards h^2; slower near the box's edges, where the
    // form factor's derivatives are singular). In the unit cube symmetry cancels it.
    let rho = 0.5;
    let stretch = |p: &Polygon| {
        let c = p.corners.map(|c| DVec3::new(3.0 * c.x, 0.5 * c.y, c.z));
        Polygon::new(&c, p.reflectance, p.emission, p.object)
    };
    let s = scene(
        cube(rho, [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
            .iter()
            .map(stretch)
            .collect(),
    );
    let exact = s.emitted_power()[0] / (1.0 - rho);
    let errs: Vec<f64> = [2u8, 3, 4]
        .iter()
        .map(|&level| {
            let r = solve(&s, &settings(level, 8)).unwrap();
            let power: f64 = (0..6).map(|p| mean(&s, &r, p) * s.polygons[p].area).sum();
            power / exact - 1.0
        })
        .collect();
    eprintln!("stretched box, ceiling emitting: power balance error at levels 2,3,4: {errs:?}");
    assert!(
        errs[0].abs() > errs[1].abs() && errs[1].abs() > errs[2].abs(),
        "{errs:?}"
    );
    assert!(errs[2].abs() < 1e-3, "{errs:?}");
}

#[test]
fn blockers_between_parallel_squares() {
    let rho = 0.5;
    let free = {
        let s = scene(parallel(rho));
        mean(&s, &solve(&s, &settings(3, 32)).unwrap(), 0)
    };
    // A small blocker halfway reduces the received radiosity.
    let mut polys = parallel(rho);
    polys.push(quad(
        DVec3::new(0.25, 0.25, 0.5),
        DVec3::X * 0.5,
        DVec3::Y * 0.5,
        0.0,
        0.0,
        2,
    ));
    let s = scene(polys);
    let r = solve(&s, &settings(3, 32)).unwrap();
    let small = mean(&s, &r, 0);
    eprintln!(
        "small blocker: {small} of free {free}, error estimate {:.2e}",
        r.error_estimate
    );
    assert!(
        small > 0.2 * free && small < 0.9 * free,
        "{small} vs {free}"
    );
    assert!(r.stats.rays_cast > 0 && r.error_estimate > 0.0);

    // A blocker covering every segment leaves the receiver dark.
    let mut polys = parallel(rho);
    polys.push(quad(
        DVec3::new(-10.0, -10.0, 0.5),
        DVec3::X * 21.0,
        DVec3::Y * 21.0,
        0.0,
        0.0,
        2,
    ));
    let s = scene(polys);
    let r = solve(&s, &settings(2, 8)).unwrap();
    assert_eq!(mean(&s, &r, 0), 0.0);
}

#[test]
fn half_plane_blocker_halves_the_received_power() {
    // A blocker over x < 0.5 at z = 0.5 stops a segment exactly when x_r + x_e < 1. Mirroring
    // both squares about x = 0.5 maps the blocked pairs onto the free ones and keeps the
    // kernel, so the receiver gets exactly half of rho F_C11. The mirror also maps the receiver
    // centres onto each other, so the point quadrature gives exactly half of the unblocked
    // discrete value: what is left is the Monte Carlo visibility error alone, over many partly
    // visible pairs.
    let rho = 0.5;
    let level = 3;
    let free = {
        let s = scene(parallel(rho));
        mean(&s, &solve(&s, &settings(level, 8)).unwrap(), 0)
    };
    let mut polys = parallel(rho);
    // Segment midpoints lie in [0,1]^2 at z = 0.5: this covers those with x < 0.5.
    polys.push(quad(
        DVec3::new(-0.5, -0.5, 0.5),
        DVec3::X,
        DVec3::Y * 2.0,
        0.0,
        0.0,
        2,
    ));
    let s = scene(polys);
    for rays in [8, 32, 128] {
        let r = solve(&s, &settings(level, rays)).unwrap();
        let got = mean(&s, &r, 0);
        let mc = got / (0.5 * free) - 1.0;
        let total = got / (0.5 * rho * F_C11) - 1.0;
        eprintln!(
            "half blocker, level {level}, {} rays: Monte Carlo error of the mean {mc:.2e}, per-leaf estimate {:.2e}, \
             error against the closed form {total:.2e}, {} rays cast",
            r.stats.rays_per_pair, r.own_error.all.visibility, r.stats.rays_cast
        );
        // The mean averages 64 receivers' independent errors (1/8 of their RMS); the estimate is
        // the RMS over all leaves, a quarter of the area the receiver's (1/2 of its RMS).
        let vis = r.own_error.all.visibility;
        assert!(mc.abs() < vis, "{mc} vs {vis}");
        assert!(vis < 2e-3, "{vis}");
        // Against the closed form the receiver quadrature's error (5e-6 at level 3) is the
        // unblocked solve's too: the difference is the Monte Carlo error.
        assert!(
            (total - (free / (rho * F_C11) - 1.0)).abs() < 2e-4,
            "{total}"
        );
    }
}

#[test]
fn error_estimate_tracks_the_actual_monte_carlo_error() {
    // A blocker casting a partial shadow; the actual error is measured against a solve with
    // 64x the rays and the same receiver rule, so only the visibility part is compared. One seed's estimate fluctuates (it is itself a two-sample estimate), so
    // compare the RMS over seeds: they agree when the two ray sets are independent and the
    // estimator is unbiased.
    let mut polys = parallel(0.5);
    polys.push(quad(
        DVec3::new(0.3, -0.2, 0.5),
        DVec3::X * 0.35,
        DVec3::Y * 0.9,
        0.0,
        0.0,
        2,
    ));
    let s = scene(polys);
    let fine = solve(
        &s,
        &ReferenceSettings {
            seed: 999,
            ..settings(2, 8192)
        },
    )
    .unwrap();
    for rays in [8, 128] {
        let (mut estimate, mut actual) = (0.0, 0.0);
        let seeds = 20;
        for seed in 0..seeds {
            let r = solve(
                &s,
                &ReferenceSettings {
                    seed,
                    ..settings(2, rays)
                },
            )
            .unwrap();
            estimate += r.own_error.all.visibility.powi(2);
            actual += compare(&s, &fine, |p, n| r.radiosity[p][n.position() as usize])
                .rms_rel_error
                .powi(2);
        }
        let (estimate, actual) = (
            (estimate / seeds as f64).sqrt(),
            (actual / seeds as f64).sqrt(),
        );
        eprintln!("{rays} rays: RMS over seeds of the estimate {estimate:.3e}, of the actual error {actual:.3e}");
        let ratio = estimate / actual;
        assert!((0.75..1.33).contains(&ratio), "estimate/actual {ratio}");
    }
}

#[test]
fn cache_round_trips_and_survives_corruption() {
    let dir = std::env::temp_dir().join(format!("miprad-reference-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut polys = parallel(0.5);
    polys.push(quad(
        DVec3::new(0.25, 0.25, 0.5),
        DVec3::X * 0.5,
        DVec3::Y * 0.5,
        0.0,
        0.0,
        2,
    ));
    let s = scene(polys);
    let set = settings(2, 8);
    let first = solve_cached(&s, &set, &dir).unwrap();
    let path = cache_path(&s, &set, &dir);
    assert!(path.exists());
    let again = solve_cached(&s, &set, &dir).unwrap();
    assert_eq!(
        again.stats, first.stats,
        "loaded, not recomputed (the timings match)"
    );
    for (a, b) in first
        .radiosity
        .iter()
        .flatten()
        .flatten()
        .zip(again.radiosity.iter().flatten().flatten())
    {
        assert!((a - b).abs() <= 1e-15 * a.abs(), "{a} vs {b}");
    }

    // A valid file is trusted: a tampered value comes back.
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v["reference"]["radiosity"][0][0][0] = serde_json::json!(42.0);
    std::fs::write(&path, v.to_string()).unwrap();
    assert_eq!(
        solve_cached(&s, &set, &dir).unwrap().radiosity[0][0][0],
        42.0
    );

    // A corrupt file is recomputed and rewritten.
    std::fs::write(&path, "{ not json").unwrap();
    let fresh = solve_cached(&s, &set, &dir).unwrap();
    assert_eq!(fresh.radiosity, solve(&s, &set).unwrap().radiosity);
    assert!(
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&path).unwrap()).is_ok()
    );

    // Other settings or other geometry, another file; threads do not change the key.
    assert_ne!(cache_path(&s, &settings(2, 32), &dir), path);
    let mut moved = s.clone();
    moved.polygons[2].corners[0].z += 1e-12;
    assert_ne!(cache_path(&moved, &set, &dir), path);
    let threads = ReferenceSettings {
        threads: 1,
        ..set.clone()
    };
    assert_eq!(cache_path(&s, &threads, &dir), path);
    assert_eq!(
        solve(&s, &threads).unwrap().radiosity,
        fresh.radiosity,
        "thread count changes nothing"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn compare_measures_relative_error() {
    let mut polys = parallel(0.5);
    polys[1].object = 1;
    let s = scene(polys);
    let r = solve(&s, &settings(2, 8)).unwrap();
    let at = |p: usize, n: NodeId| r.radiosity[p][n.position() as usize];
    let same = compare(&s, &r, at);
    assert_eq!(
        (same.rms_rel_error, same.max_rel_error, same.worst_object.1),
        (0.0, 0.0, 0.0)
    );
    let scaled = compare(&s, &r, |p, n| at(p, n).map(|b| 1.1 * b));
    assert!(
        (scaled.rms_rel_error - 0.1).abs() < 1e-12 && (scaled.max_rel_error - 0.1).abs() < 1e-12
    );
    // Only the receiver off by 20 % on one channel: that object is the worst.
    let one = compare(&s, &r, |p, n| {
        let mut b = at(p, n);
        if p == 0 {
            b[1] *= 1.2;
        }
        b
    });
    assert_eq!(one.worst_object.0, "o0");
    assert!((one.worst_object.1 - 0.2 / 3.0).abs() < 1e-12);
    assert!(
        (one.rms_rel_error - (0.5f64).sqrt() * 0.2 / 3.0).abs() < 1e-12,
        "{one:?}"
    );
    // Light where the reference is dark counts against the floor; NaN counts as infinite.
    let nan = compare(&s, &r, |p, n| if p == 0 { [f64::NAN; 3] } else { at(p, n) });
    assert!(nan.max_rel_error.is_infinite());
}

#[test]
fn bad_settings_are_errors() {
    let s = scene(parallel(0.5));
    assert!(solve(&s, &settings(13, 8)).is_err());
    assert!(solve(&s, &settings(2, 1)).is_err());
    assert!(solve(
        &s,
        &ReferenceSettings {
            tolerance: 0.0,
            ..settings(2, 8)
        }
    )
    .is_err());
    let many = scene((0..100).flat_map(|_| parallel(0.5)).collect());
    assert!(solve(&many, &settings(4, 8)).is_err());
}

/// A Cornell-like unit box of 31 polygons: 5 walls split 2x2 (20), a light just under the
/// ceiling, two blocks of 5 faces each; the front is open.
fn cornell() -> Scene {
    let mut p = Vec::new();
    let (x, y, z) = (DVec3::X, DVec3::Y, DVec3::Z);
    let walls = [
        (DVec3::ZERO, x, y, 0.7), // floor, facing +z
        (z, y, x, 0.7),           // ceiling
        (DVec3::ZERO, y, z, 0.6), // left
        (x, z, y, 0.6),           // right
        (y, x, z, 0.7),           // back, facing -y
    ];
    for (o, a, b, rho) in walls {
        for (i, j) in [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5)] {
            p.push(quad(o + a * i + b * j, a * 0.5, b * 0.5, rho, 0.0, 0));
        }
    }
    p.push(quad(
        DVec3::new(0.4, 0.4, 0.999),
        y * 0.2,
        x * 0.2,
        0.0,
        10.0,
        1,
    ));
    let block = |p: &mut Vec<Polygon>, o: DVec3, s: f64, h: f64, obj: usize| {
        let (a, b, c) = (x * s, y * s, z * h);
        p.push(quad(o + c, a, b, 0.6, 0.0, obj)); // top
        p.push(quad(o, a, c, 0.6, 0.0, obj)); // front (-y)
        p.push(quad(o + b, c, a, 0.6, 0.0, obj)); // back (+y)
        p.push(quad(o, c, b, 0.6, 0.0, obj)); // left (-x)
        p.push(quad(o + a, b, c, 0.6, 0.0, obj)); // right (+x)
    };
    block(&mut p, DVec3::new(0.15, 0.2, 0.0), 0.3, 0.3, 2);
    block(&mut p, DVec3::new(0.55, 0.5, 0.0), 0.3, 0.6, 3);
    let n = p.len();
    let mut s = scene(p);
    s.objects = vec![
        "walls".into(),
        "light".into(),
        "short".into(),
        "tall".into(),
    ];
    assert_eq!(n, 31);
    s
}

#[test]
#[ignore = "timing: cargo test --release --lib reference::tests::cornell_timing -- --ignored --nocapture"]
fn cornell_timing() {
    let s = cornell();
    for (level, rays) in [(2u8, 32u32), (3, 32), (3, 128), (4, 32)] {
        let r = solve(&s, &settings(level, rays)).unwrap();
        eprintln!(
            "cornell {} polygons, level {level}, {} rays/pair: {} patches, {} pairs ({} clear), {} rays, \
             form factors {:.2} s, solve {:.3} s ({} sweeps), error estimate {:.2e}, max sum F {:.4}, {} threads",
            s.polygons.len(),
            r.stats.rays_per_pair,
            r.stats.patches,
            r.stats.pairs,
            r.stats.clear_pairs,
            r.stats.rays_cast,
            r.stats.form_factor_time_s,
            r.stats.solve_time_s,
            r.stats.sweeps,
            r.error_estimate,
            r.stats.max_form_factor_sum,
            r.stats.threads
        );
    }
}

/// Receiver quadrature: valuing each level-2 receiver patch at 4 x 4 sub-patch centres and
/// 5 x 5 corners is the combined rule at level 4 over the receiver, so its error must match
/// level 4's (3.3e-7 for C-11, ~256x below level 2's 8.6e-5), to within the level-4 error
/// itself.
#[test]
fn receiver_points_average_the_patch_like_a_finer_level() {
    let s = scene(parallel(0.5));
    let centre = solve(&s, &settings(2, 32)).unwrap();
    let averaged = solve(
        &s,
        &ReferenceSettings {
            receiver_points: 4,
            ..settings(2, 32)
        },
    )
    .unwrap();
    let fine = solve(&s, &settings(4, 32)).unwrap();
    let err = |r: &Reference| mean(&s, r, 0) / (0.5 * F_C11) - 1.0;
    eprintln!(
        "C-11 relative error: centre {:.3e}, 4x4 points {:.3e}, level 4 {:.3e}",
        err(&centre),
        err(&averaged),
        err(&fine)
    );
    assert!(err(&averaged).abs() < 2.0 * err(&fine).abs() + 1e-5);
    assert!(err(&averaged).abs() < err(&centre).abs() / 8.0);
}

/// A unit floor (one polygon, rho 0.5) under a centred square light (E 1, rho 0) of side
/// `light` at height 1.
fn floor_and_light(light: f64) -> Vec<Polygon> {
    let h = 0.5 - light / 2.0;
    vec![
        quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0.5, 0.0, 0),
        quad(
            DVec3::new(h, h, 1.0),
            DVec3::Y * light,
            DVec3::X * light,
            0.0,
            1.0,
            1,
        ),
    ]
}

/// Corners (x, y) of the blocks or blockers: offsets against the patch grid that differ, so
/// the edges cross patches at many fractions of their width.
const SPOTS: [(f64, f64); 4] = [(0.07, 0.11), (0.58, 0.16), (0.13, 0.61), (0.66, 0.69)];

/// Four 0.15 x 0.15 x 0.15 blocks (rho 0.5, five faces) standing on the floor: contact lines
/// across floor patches, with a shadow beside each.
fn blocks_on_floor() -> Scene {
    let mut p = floor_and_light(0.5);
    let s = 0.15;
    let (a, b, c) = (DVec3::X * s, DVec3::Y * s, DVec3::Z * s);
    for (n, &(x, y)) in SPOTS.iter().enumerate() {
        let o = DVec3::new(x, y, 0.0);
        p.push(quad(o + c, a, b, 0.5, 0.0, 2 + n)); // top
        p.push(quad(o, a, c, 0.5, 0.0, 2 + n)); // front (-y)
        p.push(quad(o + b, c, a, 0.5, 0.0, 2 + n)); // back (+y)
        p.push(quad(o, c, b, 0.5, 0.0, 2 + n)); // left (-x)
        p.push(quad(o + a, b, c, 0.5, 0.0, 2 + n)); // right (+x)
    }
    scene(p)
}

/// A small light over four floating blockers (rho 0, facing down) at height 0.4: shadows with
/// narrow penumbras across the floor's patches, no contact.
fn shadow_edges() -> Scene {
    let mut p = floor_and_light(0.1);
    for (n, &(x, y)) in SPOTS.iter().enumerate() {
        let o = DVec3::new(0.5 + 0.6 * (x - 0.5), 0.5 + 0.6 * (y - 0.5), 0.4);
        p.push(quad(o, DVec3::Y * 0.12, DVec3::X * 0.15, 0.0, 0.0, 2 + n));
    }
    scene(p)
}

/// The total own error estimate (visibility and quadrature) against the actual error, measured
/// against an independent finer reference at the same level: 16 x 16 receiver points, 1024 rays
/// per pair, another seed. At contact lines (a polygon standing on a floor that is one polygon)
/// and shadow edges the receiver quadrature dominates: the visibility part alone is 3 to 40
/// times too small here.
///
/// Bounds, from measurement and from the model behind [`QUADRATURE_SCALE`]: actual/estimate
/// measured 0.39 to 1.12 (all and lit patches, 1 x 1 and 2 x 2 points). The scale assumes each
/// patch's error comes from an edge at a random offset; where the radiosity is smooth, or an
/// edge sits at an offset both rules treat alike, the estimate is larger than the error (an
/// upper bound, by up to 3 for smooth parts). So the test asks `estimate / 5 <= actual <= 2 x
/// estimate`: a missing quadrature part (the old estimate, the visibility part alone) fails the
/// upper bound, an estimate inflated tenfold the lower one. The finer reference's own estimate
/// must be at most a third of the coarse one's, so that it stands in for the truth.
#[test]
fn total_error_estimate_is_honest_at_contacts_and_shadow_edges() {
    let level = 2;
    for (name, s) in [
        ("blocks on floor", blocks_on_floor()),
        ("shadow edges", shadow_edges()),
    ] {
        let fine = solve(
            &s,
            &ReferenceSettings {
                receiver_points: 16,
                seed: 999,
                ..settings(level, 1024)
            },
        )
        .unwrap();
        for k in [1, 2] {
            let r = solve(
                &s,
                &ReferenceSettings {
                    receiver_points: k,
                    ..settings(level, 32)
                },
            )
            .unwrap();
            let all =
                compare(&s, &fine, |p, n| r.radiosity[p][n.position() as usize]).rms_rel_error;
            let (lit, worst) = lit_difference(&s, &fine, &r);
            let (e, el) = (r.own_error.all, r.own_error.lit);
            eprintln!(
                "{name}, {k}x{k} points: all patches: actual {all:.3e}, estimate {:.3e} (visibility {:.3e}, \
                 quadrature {:.3e}), actual/estimate {:.2}; lit: actual {lit:.3e}, estimate {:.3e}, actual/estimate {:.2} \
                 (worst patch {worst:?}); finer reference's own {:.2e} (lit {:.2e}), {:.1} s",
                e.total, e.visibility, e.quadrature, all / e.total,
                el.total, lit / el.total,
                fine.own_error.all.total, fine.own_error.lit.total, fine.stats.form_factor_time_s
            );
            for (actual, est, fine_est) in
                [(all, e, fine.own_error.all), (lit, el, fine.own_error.lit)]
            {
                assert!(
                    fine_est.total <= est.total / 3.0,
                    "{name} {k}: finer reference's own {fine_est:?} vs {est:?}"
                );
                assert!(
                    actual <= 2.0 * est.total,
                    "{name} {k}: actual {actual} above twice {est:?}"
                );
                assert!(
                    actual >= est.total / 5.0,
                    "{name} {k}: actual {actual} below a fifth of {est:?}"
                );
                assert!(
                    actual > 2.0 * est.visibility,
                    "{name} {k}: the visibility part alone would do: {actual} vs {est:?}"
                );
            }
        }
    }
}

/// Area-weighted RMS of the channel-averaged relative difference of `other` against
/// `reference` over the patches `reference` lights at [`LIT_FRACTION`] of its mean or more,
/// and the worst patch (polygon, position, error).
fn lit_difference(s: &Scene, reference: &Reference, other: &Reference) -> (f64, (usize, u32, f64)) {
    let level = reference.level;
    let m3 = |b: Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let leaves = || {
        s.polygons.iter().enumerate().flat_map(move |(p, poly)| {
            (0..1u32 << (2 * level))
                .map(move |pos| (p, pos, NodeId::from_position(level, pos).area(poly)))
        })
    };
    let (area, mean) = leaves().fold((0.0, 0.0), |(a, m), (p, pos, da)| {
        (a + da, m + da * m3(reference.radiosity[p][pos as usize]))
    });
    let threshold = LIT_FRACTION * mean / area;
    let (mut sq, mut lit, mut worst) = (0.0, 0.0, (0, 0, 0.0));
    for (p, pos, a) in leaves() {
        let r = reference.radiosity[p][pos as usize];
        if m3(r) < threshold {
            continue;
        }
        let o = other.radiosity[p][pos as usize];
        let e = (0..3).map(|k| (o[k] - r[k]).abs() / r[k]).sum::<f64>() / 3.0;
        if e > worst.2 {
            worst = (p, pos, e);
        }
        sq += a * e * e;
        lit += a;
    }
    ((sq / lit).sqrt(), worst)
}

fn path_traced(level: u8, paths: u32, seed: u64) -> ReferenceSettings {
    ReferenceSettings {
        paths,
        seed,
        ..settings(level, 2)
    }
}

/// The parallel squares and their patch-solve reference, exact to 1e-5 there (unoccluded
/// pairs, analytic factors, 4 x 4 receiver points).
fn parallel_squares_exact() -> (Scene, Reference) {
    let s = scene(parallel(0.7));
    let exact = solve(
        &s,
        &ReferenceSettings {
            receiver_points: 4,
            ..settings(3, 2)
        },
    )
    .unwrap();
    (s, exact)
}

/// The path-traced reference's own error estimate (its noise) against its actual error on
/// the parallel squares, where the patch solve is exact to 1e-5 (unoccluded pairs, analytic
/// factors, 4 x 4 receiver points): the ratio is chi-distributed over 64 receiver patches
/// (about 0.09 of spread), so 0.7 to 1.3 holds it at 3 sigma; an estimate that left out a
/// factor of 2 (or a stream shared between patches) fails.
#[test]
fn path_traced_reference_noise_estimate_is_honest_against_an_exact_one() {
    let (s, exact) = parallel_squares_exact();
    let traced = solve(&s, &path_traced(3, 2048, 5)).unwrap();
    let (actual, _) = lit_difference(&s, &exact, &traced);
    let estimate = traced.own_error.lit.total;
    eprintln!("parallel squares: actual {actual:.3e}, estimate {estimate:.3e}");
    assert!(estimate > 0.0 && estimate < 0.05, "{estimate}");
    let ratio = actual / estimate;
    assert!((0.7..=1.3).contains(&ratio), "actual / estimate {ratio}");
}

/// A noise target: the rounds it adds reach it, and the pooled estimate stays honest against
/// the exact reference (the same 0.7-1.3 as above), with more paths traced than without it
/// and no more than the cap allows.
#[test]
fn path_traced_reference_noise_target_is_met_and_its_estimate_stays_honest() {
    let (s, exact) = parallel_squares_exact();
    let plain = solve(&s, &path_traced(3, 512, 7)).unwrap();
    let target = 0.5 * plain.own_error.lit.total;
    let traced = solve(
        &s,
        &ReferenceSettings {
            noise: target,
            ..path_traced(3, 512, 7)
        },
    )
    .unwrap();
    let estimate = traced.own_error.lit.total;
    assert!(estimate <= target, "{estimate} > {target}");
    let (actual, _) = lit_difference(&s, &exact, &traced);
    eprintln!("noise target {target:.3e}: actual {actual:.3e}, estimate {estimate:.3e}");
    let ratio = actual / estimate;
    assert!((0.7..=1.3).contains(&ratio), "actual / estimate {ratio}");
    let (n0, n1) = (plain.stats.rays_cast as f64, traced.stats.rays_cast as f64);
    assert!(
        n1 > 3.0 * n0 && n1 <= path::MAX_PATH_SCALE * n0,
        "{n0} -> {n1}"
    );
}

/// With occlusion (contact lines, shadows) there is no exact patch value, but two path-traced
/// references of different seeds differ by their two noises in quadrature: the RMS of their
/// difference over `sqrt(e_a^2 + e_b^2)` is near 1. Over 300-odd patches, 0.75 to 1.35: the
/// relative measure divides by a noisy value, which lifts the difference of dim patches a
/// little above the noises' sum (1.19 measured on the shadow edges, 0.95 on the blocks).
#[test]
fn path_traced_reference_noise_estimate_is_honest_under_occlusion() {
    for (name, s) in [
        ("blocks on floor", blocks_on_floor()),
        ("shadow edges", shadow_edges()),
    ] {
        let a = solve(&s, &path_traced(2, 1024, 11)).unwrap();
        let b = solve(&s, &path_traced(2, 1024, 12)).unwrap();
        let (diff, _) = lit_difference(&s, &a, &b);
        let expected = a.own_error.lit.total.hypot(b.own_error.lit.total);
        eprintln!("{name}: difference {diff:.3e}, expected {expected:.3e}");
        let ratio = diff / expected;
        assert!((0.75..=1.35).contains(&ratio), "{name}: {ratio}");
    }
}

/// Where an emitter meets a receiver along an edge, next-event estimation's `1 / r^2` has an
/// infinite variance and its finite means came out low: a floor under an emitting wall (an
/// L, nothing else in the scene, so the floor's radiosity is `rho E F(x -> wall)` exactly)
/// had its row along the wall 2-5 % dark at 16,384 paths a patch and 3-4 % at 131,072. Weighted
/// against the bounce's chance of the same direction, each patch of that row is within 1 % of
/// its exact mean (a 48 x 48 midpoint rule over the analytic factor) and the row's mean within
/// 0.3 %, at 16,384 paths (the row's noise is about 0.2 % a patch).
#[test]
fn path_traced_reference_is_unbiased_along_an_edge_an_emitter_meets() {
    let rho = 0.5;
    let floor = quad(DVec3::ZERO, DVec3::Z, DVec3::X, rho, 0.0, 0);
    let wall = quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0.0, 1.0, 1);
    let s = scene(vec![floor, wall]);
    let level = 3;
    let traced = solve(&s, &path_traced(level, 16384, 3)).unwrap();
    let (floor, wall) = (&s.polygons[0], &s.polygons[1]);
    let n = 1u32 << level;
    let mut row = Vec::new();
    for pos in 0..n * n {
        let node = NodeId::from_position(level, pos);
        let c = node.corners(floor);
        // The patches that touch the wall (z = 0).
        if c.iter().map(|p| p.z).fold(f64::INFINITY, f64::min) > 0.0 {
            continue;
        }
        let m = 48;
        let (a, b) = (c[1] - c[0], c[3] - c[0]);
        let exact = rho
            * (0..m * m)
                .map(|k| {
                    let (i, j) = ((k % m) as f64 + 0.5, (k / m) as f64 + 0.5);
                    let x = c[0] + a * (i / m as f64) + b * (j / m as f64);
                    point_to_polygon(x, floor.normal, &wall.corners)
                })
                .sum::<f64>()
            / (m * m) as f64;
        let ratio = traced.radiosity_at(&s, 0, node)[0] / exact;
        assert!((ratio - 1.0).abs() < 0.01, "patch {pos}: {ratio}");
        row.push(ratio);
    }
    assert_eq!(row.len(), n as usize);
    let mean = row.iter().sum::<f64>() / row.len() as f64;
    eprintln!("the row along the wall: traced / exact {mean:.4} (patches {row:.4?})");
    assert!((mean - 1.0).abs() < 0.003, "{mean}");
}

/// Each patch has its own random stream: the thread count changes nothing, bit for bit.
#[test]
fn path_traced_reference_does_not_depend_on_the_thread_count() {
    let s = blocks_on_floor();
    let one = solve(
        &s,
        &ReferenceSettings {
            threads: 1,
            ..path_traced(1, 64, 3)
        },
    )
    .unwrap();
    let two = solve(
        &s,
        &ReferenceSettings {
            threads: 2,
            ..path_traced(1, 64, 3)
        },
    )
    .unwrap();
    assert_eq!(one.radiosity, two.radiosity);
    assert_eq!(one.own_error, two.own_error);
}
