//! The CPU reference's own error on the shipped scenes at the bench's reference settings: the
//! figures of docs/method.md (section 2.4). Ignored (minutes of CPU); run with
//!
//! ```text
//! cargo test --release --test reference_figures -- --ignored --nocapture
//! ```
//!
//! `SCENES` (comma-separated paths under the repository, default the Cornell box and the room)
//! and `LEVEL`, `RAYS`, `RECEIVER_POINTS` (overriding the bench's defaults) explore other
//! settings.

use miprad::bench::BenchSettings;
use miprad::radiosity::solver::SolveSettings;
use miprad::reference;
use miprad::scene::Scene;
use std::path::Path;

/// The scene as `miprad bench` meshes it.
fn bench_scene(path: &str) -> Scene {
    let full = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let s = Scene::load(&full).unwrap();
    miprad::session::mesh(&s, &SolveSettings::for_scene(&s))
}

#[test]
#[ignore = "minutes of CPU: cargo test --release --test reference_figures -- --ignored --nocapture"]
fn reference_own_error_on_the_shipped_scenes() {
    let scenes = std::env::var("SCENES")
        .unwrap_or_else(|_| "scenes/cornell/cornell.obj,scenes/room/room.obj".into());
    let get = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u32>().ok());
    for path in scenes.split(',') {
        let s = bench_scene(path);
        let mut set = BenchSettings::default_reference(&s, false);
        if let Some(v) = get("LEVEL") {
            set.level = v as u8;
        }
        if let Some(v) = get("RAYS") {
            set.rays = v;
        }
        if let Some(v) = get("RECEIVER_POINTS") {
            set.receiver_points = v;
        }
        // The patch solve's own estimate is what this measures (PATHS=N: a path-traced one).
        set.paths = get("PATHS").unwrap_or(0);
        let r = reference::solve(&s, &set).unwrap();
        let (all, lit) = (r.own_error.all, r.own_error.lit);
        println!(
            "{path}: {} polygons, level {}, {} rays, {k}x{k} receiver points: {} patches, {} rays \
             per occludable pair, {} rays cast, form factors {:.1} s, solves {:.1} s on {} threads",
            s.polygons.len(),
            set.level,
            set.rays,
            r.stats.patches,
            r.stats.rays_per_pair,
            r.stats.rays_cast,
            r.stats.form_factor_time_s,
            r.stats.solve_time_s,
            r.stats.threads,
            k = set.receiver_points,
        );
        for (name, e) in [("all", all), ("lit", lit)] {
            println!(
                "  {name} patches: visibility {:.3} %, quadrature {:.3} %, total {:.3} % RMS",
                100.0 * e.visibility,
                100.0 * e.quadrature,
                100.0 * e.total
            );
        }
        assert!(all.total.is_finite() && lit.total.is_finite());
    }
}
