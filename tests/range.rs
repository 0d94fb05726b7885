//! Numerical stability on lavapipe with the validation layer: range. The same closed box at
//! scales from 1e-3 to 1e4, emission from 1e-6 to 1e6 in one scene, and coplanar overlapping
//! polygons (z-fighting) solved twice. Every test states its expected value and why its
//! tolerance is what it is; the figures they print (`--nocapture`) are rows of the tables in
//! `docs/stability.md`.
//!
//! Run: `cargo test --release --test range -- --nocapture --test-threads 1` (the timings in the
//! docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use miprad::radiosity::decode::Variant;
use miprad::scene::Scene;
use miprad::vk::Gpu;

// A closed box lit by its ceiling, solved with the default settings (which scale with the
// scene). Form factors are scale invariant and nothing in the pipeline has an absolute
// epsilon (the near plane, the horizon clip and the on-edge test are relative to the scene or
// to the edge), so at power-of-two scales, where every f32 and f64 operation scales exactly,
// the object means must be bit-identical. At decimal scales the rounding of the scaled
// corners differs, a few edge pixels flip per shot and the shooter order can change: with
// plain shooting to unshot 1 % measured 4.1e-4 (1e-3) and 8.7e-4 (1e4) relative over ~1,300
// shots. Since the default stop became an error estimate of 1 % (with overshooting, ~400
// shots), two runs can stop a few shots apart with up to 1 % still to move (measured 3e-3 to
// 8e-3), which is the stop, not the scale: so the solves here run to an estimate of 1e-4
// (measured then 9.4e-5 at 1e-3 and 4.6e-5 at 1e4).
#[test]
fn closed_box_at_1e_minus_3_1_and_1e4_units_gives_the_same_radiosity() {
    let mut base = closed_box([1.0, 1.3, 0.8], 0.6, 0.0);
    base.polygons[1].emission = [1.0; 3];
    let gpu = gpu();
    let converged = |scene: &Scene| {
        let mut s = settings(scene, Variant::HybridClamp);
        s.tolerance = Some(1e-4);
        s
    };
    let reference = solve_means(&gpu, &base, &converged(&base));
    for (k, tol) in [
        (1.0 / 1024.0, 0.0),
        (8192.0, 0.0),
        (1e-3, 2e-3),
        (1e4, 2e-3),
    ] {
        let scene = scaled_scene(&base, k);
        let means = solve_means(&gpu, &scene, &converged(&scene));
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
/// the same nodes whatever its power), with the paper's shooters: strong shooters are chosen by
/// their share of the scene's unshot power, which another light changes.
fn floor_leaves(gpu: &Gpu, scene: &Scene) -> Vec<[f64; 3]> {
    let mut s = settings(scene, Variant::HybridClamp);
    s.hierarchy.strong_fraction = 0.0;
    s.until = Some(0.0);
    s.shots = Some(10_000);
    s.max_res = 128;
    s.min_res = 128;
    let solved = miprad::session::solve(gpu, scene, &s, |_| {}).unwrap();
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
        let solved = miprad::session::solve(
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
