//! Numerical stability on lavapipe with the validation layer: extreme geometry. Receivers in
//! contact with the shooter along an edge (also as thin strips), a receiver crossing the
//! shooter's horizon, long floors seen at grazing angles (cut into pieces and kept whole), the
//! mip level on slivers one or two pixel rows tall, and the T-junctions that cutting leaves.
//! Every test states its expected value and why its tolerance is what it is; the figures they
//! print (`--nocapture`) are rows of the tables in `docs/stability.md` ("finding N" below is the
//! N-th entry of its list of findings).
//!
//! Run: `cargo test --release --test geometry -- --nocapture --test-threads 1` (the timings in
//! the docs come from a single-threaded run; the assertions hold either way).

mod common;

use common::*;
use glam::DVec3;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::{closed_form, point_to_polygon};
use miprad::radiosity::hemicube::Hemicube;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::vk::Gpu;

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
        let scene = miprad::session::mesh(&whole, &s);
        assert!(scene.polygons.len() > 2, "the strip is cut");
        // The paper's method (no closure, links where the mip selection puts them) is the leaf
        // midpoint rule on the GPU; closure (the default) also delivers what the pixels saw
        // where the links fall short. (Near receivers finer without closure: -1.4 % against the
        // midpoint rule on the thin emitter, nodes finer than its pixels that no pixel centre
        // hits.)
        let mut paper = s.clone();
        paper.closure = false;
        paper.near_receiver = 0.0;
        let b = receiver_b(&gpu, &scene, &paper);
        let closed = receiver_b(&gpu, &scene, &s);
        let mut sp = paper.clone();
        sp.variant = Variant::Hemicube;
        let pixel = receiver_b(&gpu, &scene, &sp);
        let hier = Hierarchy::new(&scene, &s.hierarchy).unwrap();
        let mid = object_midpoint_b(&scene, &hier, 1, &whole.polygons[0].corners);
        let rel = b / exact - 1.0;
        eprintln!(
            "| thin strip, C-14 W {w} H {h}, patch {:.4} ({} polygons) | {exact:.7} | {b:.7} ({rel:+.2e}; leaf midpoint rule {:+.2e}), hemicube {:+.2e}, with closure {:+.2e} | default | |",
            s.hierarchy.patch_size,
            scene.polygons.len(),
            mid / exact - 1.0,
            pixel / exact - 1.0,
            closed / exact - 1.0
        );
        assert!(
            (b / mid - 1.0).abs() < 1e-2,
            "W {w} H {h}: {b} vs midpoint {mid}"
        );
        if patch.is_some() || w < h {
            assert!(rel.abs() < 2e-2, "W {w} H {h}: {b} vs {exact}");
        }
        // Measured with closure: +5.0e-4 and -1.5e-3 at the default patch size.
        assert!(
            (closed / exact - 1.0).abs() < 2e-2,
            "W {w} H {h} closed: {closed} vs {exact}"
        );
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
    let scene = wall_crossing_the_horizon();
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
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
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
        let scene = miprad::session::mesh(&whole, &s);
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
        // The paper's shooters: the wall as one shot. With strong shooters (the default) the
        // wall shoots as four nodes, and for the two on the contact line the links' midpoint
        // sum exceeds what the pixels saw, so closure delivers the links': +2.6 % at L 20
        // (measured). The cut floor (the default, above) is within 1e-3 either way.
        s.hierarchy.strong_fraction = 0.0;
        assert_eq!(miprad::session::mesh(&scene, &s).polygons.len(), 2);
        // Closure (the default) lifts the contact row to what the pixels saw: measured
        // +9.6e-5 of C-14 at L 20, against the midpoint rule's -6.7 %.
        let closed = receiver_b(&gpu, &scene, &s);
        eprintln!(
            "| grazing, kept whole, L {l}, with closure | {exact:.7} | {closed:.7} ({:+.2e}) |",
            closed / exact - 1.0
        );
        assert!(
            (closed / exact - 1.0).abs() < 1e-2,
            "L {l} closed: {closed} vs {exact}"
        );
        s.closure = false;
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
    let scene = miprad::session::mesh(&whole, &s);
    let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
    let depth = h.depth(1);
    assert_eq!((depth, h.max_depth()), (3, 3));
    let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
    let hemicube = session.solver.hemicube_mut();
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

// Near receivers finer (`SolveSettings::near_receiver`): a unit ceiling met at grazing angles
// by a small shooter just below it (0.1 x 0.1, its centre 5 cm under the ceiling), as a Cornell
// box's wall node meets its ceiling. Expected: every ceiling pixel names a node no larger than
// K times its distance to the shooter's centre, or one at the ceiling's deepest level. The
// shader asks it of the pixel's point, and a node holding that point has its centre within
// half a diagonal of it, so side <= K d_centre / (1 - K / sqrt 2) is the bound here (exact
// arithmetic; 1e-4 covers f32). With the rule off the mip selection links coarser nodes there
// (the pixels' footprint is long at grazing angles): counted, so the test shows the rule at work.
#[test]
fn near_receivers_are_linked_no_coarser_than_a_fraction_of_their_distance() {
    let gpu = gpu();
    let shooter = quad(
        [
            [0., 0.45, 0.9],
            [0., 0.55, 0.9],
            [0., 0.55, 1.0],
            [0., 0.45, 1.0],
        ],
        0.0,
        1.0,
        0,
    );
    let ceiling = quad(
        [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
        0.5,
        0.0,
        1,
    );
    let scene = Scene::from_polygons(
        "grazing ceiling",
        vec![shooter, ceiling],
        vec!["emitter".into(), "ceiling".into()],
    );
    let k = f64::from(SolveSettings::DEFAULT_NEAR_RECEIVER);
    let mut coarse = [0usize; 2];
    let mut seen = [0usize; 2];
    for (i, on) in [false, true].into_iter().enumerate() {
        let mut s = settings(&scene, Variant::Analytic);
        s.hierarchy.patch_size = 0.03;
        s.near_receiver = if on { k as f32 } else { 0.0 };
        let h = Hierarchy::new(&scene, &s.hierarchy).unwrap();
        let depth = h.depth(1);
        assert!(depth >= 5, "ceiling depth {depth}");
        let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
        let shot = root_shot(&scene, 0, 64);
        let rb = session.solver.hemicube_mut().render(&shot).unwrap();
        let poly = &scene.polygons[1];
        for p in rb.pixels.iter().filter(|p| p[0] as usize == 2) {
            seen[i] += 1;
            let node = NodeId::from_position(p[2] as u8, p[1] as u32);
            // The ceiling is a unit square: a node's side is 2^-level.
            let side = 1.0 / f64::from(1u32 << node.level);
            let d = (node.centre(poly) - shot.centre).length();
            let bound = k * d / (1.0 - k / 2f64.sqrt());
            if node.level < depth && side > bound * (1.0 + 1e-4) {
                coarse[i] += 1;
            }
        }
    }
    eprintln!(
        "| near receivers, a grazing ceiling over a 0.1 shooter 5 cm below it, K = {k} | no node above the bound | rule off: {} of {} pixels above it; on: {} of {} | 0 | |",
        coarse[0], seen[0], coarse[1], seen[1]
    );
    assert!(seen[0] > 1000 && seen[1] > 1000, "{seen:?} ceiling pixels");
    assert_eq!(
        coarse[1], 0,
        "{} of {} pixels coarser than the bound",
        coarse[1], seen[1]
    );
    assert!(
        coarse[0] > 100,
        "the rule off: only {} pixels coarser",
        coarse[0]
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
    let scene = miprad::session::mesh(&whole, &s);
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
    let mut session = miprad::session::Session::new(&gpu, &scene, &s).unwrap();
    let hemicube = session.solver.hemicube_mut();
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
