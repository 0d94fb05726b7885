//! Leaving out what a scene does not need changes no result: each scene solved with and without
//! (`--no-leave-out`), validation on, with the default settings. Both runs get the same ID
//! texture (its level count is the deepest polygon's by the depth rule either way: the texture's
//! size alone moves lavapipe's mip choice across rounding boundaries for a few pixels).

mod common;

use common::*;
use miprad::radiosity::report::LeftOutKind;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;

fn solve_both(
    scene: &Scene,
    shots: usize,
) -> (
    miprad::radiosity::report::Report,
    miprad::radiosity::report::Report,
) {
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(scene);
    s.shots = Some(shots);
    let with = miprad::session::solve(&gpu, scene, &s, |_| {})
        .unwrap()
        .report;
    s.hierarchy.leave_out = false;
    let without = miprad::session::solve(&gpu, scene, &s, |_| {})
        .unwrap()
        .report;
    assert_eq!(with.scene.texture_levels, without.scene.texture_levels);
    assert_clean(&gpu);
    (with, without)
}

fn max_object_difference(
    a: &miprad::radiosity::report::Report,
    b: &miprad::radiosity::report::Report,
) -> f64 {
    a.objects
        .iter()
        .zip(&b.objects)
        .flat_map(|(x, y)| {
            (0..3).map(move |k| {
                (x.mean_radiosity[k] - y.mean_radiosity[k]).abs() / y.mean_radiosity[k].max(1e-12)
            })
        })
        .fold(0.0, f64::max)
}

// Culling changes the draw order, so depth ties between coplanar surfaces (hall columns stand
// on the floor) may resolve differently for a few pixels: measured 0.11 % at most on the hall,
// 0.0 on the Cornell box; 0.5 % bounds it.
#[test]
fn culling_before_the_draw_changes_no_object_by_more_than_half_a_percent() {
    for name in ["cornell", "room"] {
        let path = format!("{}/scenes/{name}/{name}.obj", env!("CARGO_MANIFEST_DIR"));
        let loaded = Scene::load(std::path::Path::new(&path)).unwrap();
        // As solve runs it: elongated quads cut.
        let scene = miprad::session::mesh(&loaded, &SolveSettings::for_scene(&loaded));
        let (with, without) = solve_both(&scene, 24);
        let culled = with.left_out(LeftOutKind::CulledDraws).unwrap();
        assert!(culled.count > 0, "{name}: nothing culled");
        assert!(without.left_out.is_empty());
        let d = max_object_difference(&with, &without);
        eprintln!("{name}: objects differ by {d:.2e} at most");
        assert!(d < 5e-3, "{name}: objects differ by {d}");
    }
}

// A convex room: every shot provably sees no occluder, so the hybrid variants skip the
// partial-occlusion pass. Run anyway, the pass still flags a few nodes (neighbours no pixel
// centre happened to sample: the rule's false positives), whose clamped values move the
// objects by ~1e-5 (measured 1.4e-5); skipping it removes that error. 1e-4 bounds it.
#[test]
fn a_convex_box_skips_the_occlusion_pass_with_the_same_result() {
    let scene = closed_box([1.0, 1.5, 0.7], 0.5, 0.0);
    let mut scene = scene;
    scene.polygons[1].emission = [2.0; 3];
    let (with, without) = solve_both(&scene, 20);
    let skipped = with.left_out(LeftOutKind::OcclusionPasses).unwrap();
    assert_eq!(skipped.count, 20);
    let d = max_object_difference(&with, &without);
    assert!(with.history.iter().all(|h| h.decode.partial == 0));
    assert!(d < 1e-4, "objects differ by {d}");
}

// Receivers of reflectance 0 take no updates, and polygons that neither reflect nor emit keep
// no hierarchy: a black floor under a light in a box. The box is convex, so the occlusion pass
// is also skipped (1e-4 as above).
#[test]
fn black_receivers_take_no_updates_and_keep_only_their_root() {
    let mut scene = closed_box([1.0, 1.0, 1.0], 0.5, 0.0);
    scene.polygons[1].emission = [2.0; 3];
    scene.polygons[0].reflectance = [0.0; 3];
    let (with, without) = solve_both(&scene, 10);
    let updates = with.left_out(LeftOutKind::BlackUpdates).unwrap();
    assert!(updates.count > 0);
    let inert = with.left_out(LeftOutKind::InertHierarchy).unwrap();
    assert_eq!(inert.count, 1);
    assert!(inert.saved.unwrap() > 0.0);
    assert!(with.scene.nodes < without.scene.nodes);
    let d = max_object_difference(&with, &without);
    assert!(d < 1e-4, "objects differ by {d}");
}
