//! Numerical stability on lavapipe with the validation layer: polygon and node counts at the
//! ID encoding's limits. More than 65,536 polygons, a polygon at the deepest level, and the
//! settings and scenes beyond the limits, which must be clear errors (the hierarchy's one
//! before anything is allocated: this file's global allocator records the largest request).
//! Every test states its expected value and why its tolerance is what it is; the figures they
//! print (`--nocapture`) are rows of the tables in `docs/stability.md`.
//!
//! Run: `cargo test --release --test id_limits -- --nocapture --test-threads 1` (the timings in
//! the docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::point_to_polygon;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::report::Report;
use miprad::scene::{Polygon, Scene};
use std::time::Instant;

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
    let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
    let solver = &mut session.solver;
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
    let report = Report::new(&gpu.name, 0, solver);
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
    let err = Hierarchy::new(&scene, &s.hierarchy).unwrap_err();
    let e = err.to_string();
    eprintln!("| max level 13 | clear error | {e} | | |");
    assert!(
        matches!(
            err,
            miprad::Error::Setting {
                setting: miprad::Setting::MaxLevel,
                ..
            }
        ) && e.contains("13")
            && e.contains("12"),
        "{e}"
    );
    assert!(miprad::session::solve(&gpu(), &scene, &s, |_| {}).is_err());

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
    let err = Hierarchy::new(&scene, &s.hierarchy).unwrap_err();
    let e = err.to_string();
    let largest = LARGEST.with(|l| l.get());
    eprintln!(
        "| 5 polygons at depth 12 ({} nodes) | clear error before allocating | {e}; largest allocation {largest} B, {:.1} ms | | |",
        5 * tree_size(12),
        t.elapsed().as_secs_f64() * 1e3
    );
    assert!(
        matches!(
            err,
            miprad::Error::Setting {
                setting: miprad::Setting::PatchSize,
                ..
            }
        ) && e.contains(&MAX_NODES.to_string()),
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
