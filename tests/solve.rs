//! Whole solves on lavapipe with the validation layer, against the closed forms in
//! docs/method.md.

mod common;

use common::*;
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::{closed_form, point_to_polygon};
use miprad::radiosity::hemicube::Hemicube;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;

fn receiver_mean(scene: &Scene, settings: &SolveSettings) -> f64 {
    let gpu = gpu();
    let solved = miprad::session::solve(&gpu, scene, settings, |_| {}).expect("solve");
    assert_clean(&gpu);
    let r = solved
        .report
        .objects
        .iter()
        .find(|o| o.name == "receiver")
        .expect("receiver object");
    r.mean_radiosity[0]
}

// One emitter (rho 0, E = 1) and one receiver (rho 0.5) that sees nothing else: the receiver's
// mean radiosity is rho * F(receiver -> emitter) * E exactly. The analytic variants evaluate
// F at each linked node's centre: a midpoint rule over nodes of one to two pixels (level 6-7
// here), whose relative error is O(h^2) ~ 1e-4; the f32 shader adds ~1e-6. 0.5 % covers both
// with margin (measured: 0.00 %). Pixel counting is held to 1 %: the receiver covers ~1e4
// pixels of a 256 hemicube, and its aliasing error is ~1/sqrt(pixels) (measured +0.24 %).
#[test]
fn parallel_unit_squares_match_c11() {
    let exact = 0.5 * 0.1998248957;
    assert!((closed_form::parallel_rectangles(1.0, 1.0, 1.0) - 0.1998248957).abs() < 1e-9);
    let scene = parallel_squares(0.5);
    for (variant, tol) in [
        (Variant::HybridClamp, 0.005),
        (Variant::Analytic, 0.005),
        (Variant::Hemicube, 0.01),
    ] {
        let b = receiver_mean(&scene, &settings(&scene, variant));
        assert!((b / exact - 1.0).abs() < tol, "{variant:?}: {b} vs {exact}");
    }
}

// As above; the receiver meets the emitter along an edge where F rises steeply to 0.5, so the
// midpoint rule's error is larger there (measured -0.07 % for hybrid-clamp, -0.15 % hemicube).
#[test]
fn perpendicular_unit_squares_match_c14() {
    let exact = 0.5 * 0.2000437761;
    let scene = perpendicular_squares(0.5);
    for (variant, tol) in [
        (Variant::HybridClamp, 0.005),
        (Variant::Analytic, 0.005),
        (Variant::Hemicube, 0.01),
    ] {
        let b = receiver_mean(&scene, &settings(&scene, variant));
        assert!((b / exact - 1.0).abs() < tol, "{variant:?}: {b} vs {exact}");
    }
}

// A closed box of uniform rho = 0.5 and E = 1 has B = E / (1 - rho) = 2 on every patch. The
// solve stops at unshot 1e-3 of emitted; the remaining unshot power would add at most
// rho/(1-rho) * 1e-3 relative. The form factors of each shot sum to 1 only up to the midpoint
// error of the node centres, largest along the box's contact edges (the reference solver sees
// the same O(h) effect, ~1e-3); measured -0.5 % for hybrid-clamp, -0.4 % for pixel counting.
// 1 % bounds both.
#[test]
fn closed_box_of_uniform_emission_has_b_equal_two_everywhere() {
    let scene = closed_box([1.0, 1.3, 0.8], 0.5, 1.0);
    let gpu = gpu();
    for variant in [Variant::HybridClamp, Variant::Hemicube] {
        let mut s = settings(&scene, variant);
        s.until = Some(1e-3);
        let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).expect("solve");
        for o in &solved.report.objects {
            for k in 0..3 {
                assert!(
                    (o.mean_radiosity[k] / 2.0 - 1.0).abs() < 0.01,
                    "{variant:?} {}: {:?}",
                    o.name,
                    o.mean_radiosity
                );
            }
        }
    }
    assert_clean(&gpu);
}

// The power identity at every shot: sum A B + rho/(1-rho) sum A dB stays equal to
// sum A E / (1 - rho) in a closed scene of uniform rho, up to the form factors' sum error per
// shot (each shot moves power with form factors summing to 1 +- a few 1e-3).
#[test]
fn power_identity_holds_at_every_shot() {
    let scene = closed_box([1.0, 1.0, 1.0], 0.5, 0.0);
    let mut scene = scene;
    scene.polygons[1].emission = [3.0; 3];
    let rho: f64 = 0.5;
    let s = settings(&scene, Variant::HybridClamp);
    let gpu = gpu();
    let mut session = Session::new(&gpu, &scene, &s).unwrap();
    let solver = &mut session.solver;
    let emitted: f64 = scene.emitted_power().iter().sum();
    let expected = emitted / (1.0 - rho);
    for shot in 0..40 {
        if solver.step().unwrap().is_none() {
            break;
        }
        let h = &solver.hierarchy;
        let total: f64 = h.total_power_exact().iter().sum();
        let unshot: f64 = h.unshot_power_exact().iter().sum();
        let bookkept: f64 = h.total_power().iter().sum();
        // Bookkeeping is exact in f64.
        assert!(
            (bookkept / total - 1.0).abs() < 1e-9,
            "shot {shot}: {bookkept} vs {total}"
        );
        let identity = total + rho / (1.0 - rho) * unshot;
        assert!(
            (identity / expected - 1.0).abs() < 0.01,
            "shot {shot}: {identity} vs {expected}"
        );
        // Unshot power never rises.
        if shot > 0 {
            let prev = solver.history[shot - 1].unshot_fraction;
            assert!(solver.history[shot].unshot_fraction <= prev * (1.0 + 1e-12));
        }
    }
    assert_clean(&gpu);
}

/// Renders one shot directly and checks every link's GPU analytic value against the f64 twin.
fn check_twin(scene: &Scene, shooter: usize, max_abs: f64, max_rel: f64) -> usize {
    let s = settings(scene, Variant::Analytic);
    let gpu = gpu();
    let shot = root_shot(scene, shooter, 128);
    let (_, links) = render_links(&gpu, scene, &s, &shot);
    // Fill-ins of split nodes carry the twin's value already: compare the shader's values only.
    for l in links.iter().filter(|l| !l.fill_in) {
        let p = &scene.polygons[l.polygon];
        let twin = point_to_polygon(l.node.centre(p), p.normal, &shot.corners).max(0.0);
        let err = (l.analytic_ff - twin).abs();
        assert!(
            err <= max_abs || err <= max_rel * twin,
            "poly {} node {:?}: gpu {} twin {}",
            l.polygon,
            l.node,
            l.analytic_ff,
            twin
        );
    }
    assert_clean(&gpu);
    links.len()
}

// f32 in the shader against f64: positions are relative to the scene centre, so rounding is
// ~6e-8 of the scene size per coordinate; the form factor's condition number near contact and
// at grazing angles is large, hence the absolute floor 1e-5 beside 1e-3 relative.
#[test]
fn gpu_analytic_form_factor_matches_the_f64_twin() {
    let n = check_twin(&parallel_squares(0.5), 0, 1e-5, 1e-3);
    assert!(n > 100, "only {n} links");
    check_twin(&perpendicular_squares(0.5), 0, 1e-5, 1e-3);
    // Every face of a box shooting to the other five: receivers in contact along edges.
    let b = closed_box([1.0, 2.0, 0.5], 0.5, 1.0);
    for s in 0..6 {
        check_twin(&b, s, 1e-5, 1e-3);
    }
}

// The ID path exactly: every top-face pixel that sees the receiver of the parallel squares must
// name polygon 1 and, at the level the hardware chose, the node whose parameter rectangle
// contains the point the pixel's centre ray hits (pixels within 1e-3 of a node edge skipped:
// f32 rounding may put them on either side).
#[test]
fn ids_decode_exactly() {
    use glam::DVec3;
    let scene = parallel_squares(0.5);
    let s = settings(&scene, Variant::Analytic);
    let gpu = gpu();
    let mut session = Session::new(&gpu, &scene, &s).unwrap();
    let hemicube = session.solver.hemicube_mut();
    let poly = &scene.polygons[0];
    let c = poly.corners;
    let res = 128u32;
    let shot = root_shot(&scene, 0, res);
    let readback = hemicube.render(&shot).unwrap();
    // The top face: right = tangent (+y here), up (row 0) = +bitangent = n x t.
    let n = poly.normal;
    let t = (c[1] - c[0]).normalize();
    let b = n.cross(t);
    let (mut checked, mut hit) = (0, 0);
    for py in 0..res {
        for px in 0..res {
            let sx = (px as f64 + 0.5) / res as f64 * 2.0 - 1.0;
            let sy = (py as f64 + 0.5) / res as f64 * 2.0 - 1.0;
            let dir: DVec3 = n + sx * t - sy * b;
            let p = readback.pixels[(py * 3 * res + px) as usize];
            // Ray from the centre (z = 1) down to z = 0.
            let s_hit = -shot.centre.z / dir.z;
            let q = shot.centre + s_hit * dir;
            let inside = (0.0..=1.0).contains(&q.x) && (0.0..=1.0).contains(&q.y);
            if !inside {
                continue;
            }
            hit += 1;
            assert_eq!(
                p[0], 2.0,
                "pixel ({px},{py}) sees {q:?} but holds polygon {}",
                p[0]
            );
            let level = p[2] as u8;
            let node = NodeId::from_position(level, p[1] as u32);
            let k = f64::from(1u32 << level);
            // The receiver's map: P(u,v) = (u, v, 0).
            let (u, v) = (q.x * k, q.y * k);
            let near_edge = (u - u.round()).abs() < 1e-3 * k.max(1.0)
                || (v - v.round()).abs() < 1e-3 * k.max(1.0);
            if near_edge {
                continue;
            }
            assert_eq!(
                (node.x, node.y),
                (u.floor() as u32, v.floor() as u32),
                "pixel ({px},{py}) level {level}"
            );
            checked += 1;
        }
    }
    assert!(
        hit > 1000 && checked > hit / 2,
        "hit {hit} checked {checked}"
    );
    assert_clean(&gpu);
}

// Randomised configurations: quads of random size, position and orientation around a shooter,
// many crossing its horizon (clipped in the shader and in the twin alike), some grazing.
#[test]
fn gpu_analytic_form_factor_matches_the_twin_on_random_scenes() {
    let mut rnd = xorshift(0x9E3779B97F4A7C15);
    for _ in 0..3 {
        let scene = random_quads(10, &mut rnd);
        check_twin(&scene, 0, 1e-5, 1e-3);
        check_twin(&scene, 3, 1e-5, 1e-3);
    }
}

// Depth and near plane at extreme scales: the same parallel squares at 1e-3 and 1e4 units give
// the same receiver radiosity (form factors are scale invariant) to the f32 rounding of the
// relative positions, far below the method's 0.5 % error.
#[test]
fn the_same_scene_at_1e_minus_3_and_1e4_units_gives_the_same_radiosity() {
    let base = parallel_squares(0.5);
    // The paper's shooters. Known and not yet explained: at scale 1e-3 the light's shots link
    // 5,296 nodes where scale 1 links 16,384 (the same shooters, levels and resolutions), so
    // the mip levels the texture picks depend on the scale; the receiver's mean still agrees to
    // 1e-4 with the paper's shooters, but strong shooters (more light shots, each another
    // resolution) amplify it to 1e-3.
    let pinned = |scene: &Scene| {
        let mut s = settings(scene, Variant::HybridClamp);
        s.hierarchy.strong_fraction = 0.0;
        s
    };
    let reference = receiver_mean(&base, &pinned(&base));
    for scale in [1e-3, 1e4] {
        let scene = scaled_scene(&base, scale);
        let b = receiver_mean(&scene, &pinned(&scene));
        assert!(
            (b / reference - 1.0).abs() < 1e-4,
            "scale {scale}: {b} vs {reference}"
        );
    }
}

// Cut polygons' pieces shot together in runs: a closed 6 x 1 x 1 box whose four long faces
// are cut into six pieces each (aspect 6 above the default 4), with shooters of 1.3 m, so
// runs are shorter than 2.6 m: three runs of two pieces a face. The power identity holds at
// every shot, runs included (the bookkeeping to 1e-9, the identity to the form factors'
// 1 %), with plain shooting and with the default acceleration (whose residuals leave pieces
// of one run with debts of either sign). With plain shooting, uniform rho = 0.5 and E = 1
// give B = 2 on every patch exactly; measured -0.11..+0.02 % (each piece by itself -0.13..
// -0.06 %), so 0.5 % leaves a margin of four and still fails a run's near links weighted
// by whole pieces (+1.0 % on an end face; they are weighted by the pieces' parts). (The
// default acceleration's stop leaves -1.2..+1.1 % here, runs or not.) The solve is
// deterministic.
#[test]
fn runs_of_pieces_keep_the_closed_box_exact_and_the_power_identity() {
    use miprad::radiosity::solver::Acceleration;
    let loaded = closed_box([6.0, 1.0, 1.0], 0.5, 1.0);
    let gpu = gpu();
    for (accel, repeats) in [(Acceleration::Plain, 2), (Acceleration::Auto, 1)] {
        let mut s = settings(&loaded, Variant::HybridClamp);
        s.hierarchy.shooter_size = 1.3;
        // Every face emits, so a run of two pieces holds 2 of 26 units of power, above the
        // strong-shooter share that is shot finer.
        s.hierarchy.strong_fraction = 0.0;
        s.accel = accel;
        s.until = Some(1e-3);
        let scene = miprad::session::mesh(&loaded, &s);
        assert_eq!(scene.polygons.len(), 2 + 4 * 6);
        let expected: f64 = scene.emitted_power().iter().sum::<f64>() / 0.5;
        let mut histories = Vec::new();
        for _ in 0..repeats {
            let mut session = Session::new(&gpu, &scene, &s).unwrap();
            let solver = &mut session.solver;
            while !solver.done() && solver.step().unwrap().is_some() {
                let h = &solver.hierarchy;
                let total: f64 = h.total_power_exact().iter().sum();
                let unshot: f64 = h.unshot_power_exact().iter().sum();
                let bookkept: f64 = h.total_power().iter().sum();
                let shot = solver.history.len();
                assert!(
                    (bookkept / total - 1.0).abs() < 1e-9,
                    "{accel:?} shot {shot}"
                );
                let identity = total + unshot;
                assert!(
                    (identity / expected - 1.0).abs() < 0.01,
                    "{accel:?} shot {shot}: {identity} vs {expected}"
                );
            }
            let runs = solver.history.iter().filter(|r| r.pieces > 1).count();
            assert!(runs > 0, "{accel:?}: no shot took a run of pieces");
            let solved = session.finish().unwrap();
            if accel == Acceleration::Plain {
                for o in &solved.report.objects {
                    assert!(
                        (o.mean_radiosity[0] / 2.0 - 1.0).abs() < 0.005,
                        "{}: {:?}",
                        o.name,
                        o.mean_radiosity
                    );
                }
            }
            histories.push(
                solved
                    .report
                    .history
                    .iter()
                    .map(|r| (r.polygon, r.level, r.pieces, r.res, r.power))
                    .collect::<Vec<_>>(),
            );
        }
        assert!(histories.windows(2).all(|w| w[0] == w[1]), "{accel:?}");
    }
    assert_clean(&gpu);
}

/// The light's direct share on a face it reaches at grazing incidence follows the closed form
/// row by row. The Cornell box's short block face 7 (facing the red wall, the light nearly
/// straight above it) after the light's 16 shots, plain shooting: per row of level-4 nodes up
/// the face (16 across; nothing shadows the face from the light), our radiosity over `rho E F(centre -> light)` (the `f64` twin, the light clipped to the node's tangent
/// plane). The mip selection links this face two rows to a node, and the factor grows by about
/// 6.5 % per row; a link refined only where its children differ by a tenth or more left the
/// rows alternating by 6.5 %. Measured now: rows within 1 % of the closed form, alternating by
/// 0.9 %.
#[test]
fn a_lights_direct_share_at_grazing_incidence_follows_the_closed_form_row_by_row() {
    let loaded = Scene::load(std::path::Path::new(&cornell())).unwrap();
    let mut s = SolveSettings::for_scene(&loaded);
    let scene = miprad::session::mesh(&loaded, &s);
    s.shots = Some(16);
    s.accel = miprad::radiosity::solver::Acceleration::Plain;
    let gpu = gpu();
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_clean(&gpu);
    assert!(
        solved.report.history.iter().all(|h| h.polygon == 1),
        "the light's shots"
    );
    let (light, face) = (&scene.polygons[1], &scene.polygons[7]);
    assert!(
        face.normal.x > 0.9 && face.normal.y.abs() < 1e-9,
        "face 7: {:?}",
        face.normal
    );
    let h = &solved.hierarchy;
    let level = 4.min(h.depth(7));
    let n = 1u32 << level;
    let corners = &light.corners[..light.sides as usize];
    let row = |x: u32| {
        let (mut ours, mut exact) = (0.0, 0.0);
        for y in 0..n {
            let node = NodeId::new(level, x, y);
            let f = point_to_polygon(node.centre(face), face.normal, corners);
            let b = h.radiosity(7, node);
            for ((b, rho), e) in b.iter().zip(face.reflectance).zip(light.emission) {
                ours += b;
                exact += rho * e * f;
            }
        }
        ours / exact
    };
    let rows: Vec<f64> = (0..n).map(row).collect();
    println!("face 7, ours over the closed form by row: {rows:.4?}");
    let mean = |k: usize| rows.iter().skip(k).step_by(2).sum::<f64>() / f64::from(n / 2);
    let alternation = mean(0) / mean(1) - 1.0;
    // 2 %: twice the 0.9 % measured, a third of the 6.5 % before.
    assert!(alternation.abs() < 0.02, "rows alternate by {alternation}");
    // 3 %: the largest row's measured 1 % (the links' values are the twin's at their own
    // centres, the pixels' coverage decides which nodes are linked) with room for the mip
    // selection's rounding on another driver.
    for (x, r) in rows.iter().enumerate() {
        assert!((r - 1.0).abs() < 0.03, "row {x}: {r}");
    }
}

/// Far receivers take a shooter's radiosity where it lies. A wall (x = 1, 2 x 2 m, facing -x)
/// lit by a small emitter beside its top corner, then shot as its four 1 m nodes, plain
/// shooting, no closure; two small receivers 4 m away (three node diagonals: far), one level
/// with the wall's top half, one with its bottom half. After those five shots each receiver's
/// radiosity is `rho sum_leaves B_leaf F(c -> leaf)` from the wall's leaves as the emitter left
/// them (read back, the `f64` polygon factor at the receiver's centre): the transfer from the
/// wall's parts. The shot's weights keep the total it delivers, so the test is the ratio of
/// the two receivers: within 0.3 % of the parts' ratio (measured 0.04 %), where each node taken
/// as uniform is 2.3 % off; with far receivers unweighted the solve gave the uniform nodes'
/// ratio (1.1674 against their 1.1676 and the parts' 1.1949).
#[test]
fn far_receivers_take_a_shooters_radiosity_where_it_lies() {
    let emitter = quad(
        [
            [0.5, 0.4, 1.05],
            [0.5, 0.8, 1.05],
            [0.5, 0.8, 1.35],
            [0.5, 0.4, 1.35],
        ],
        0.0,
        10.0,
        0,
    );
    let wall = quad(
        [[1., -1., -1.], [1., -1., 1.], [1., 1., 1.], [1., 1., -1.]],
        0.8,
        0.0,
        1,
    );
    let receiver = |y: f64, object: usize| {
        quad(
            [
                [-3., y - 0.1, -0.1],
                [-3., y + 0.1, -0.1],
                [-3., y + 0.1, 0.1],
                [-3., y - 0.1, 0.1],
            ],
            0.5,
            0.0,
            object,
        )
    };
    let scene = Scene::from_polygons(
        "far",
        vec![emitter, wall, receiver(1.0, 2), receiver(-1.0, 3)],
        vec!["emitter".into(), "wall".into(), "up".into(), "down".into()],
    );
    assert!(scene.polygons[0].normal.x > 0.99 && scene.polygons[1].normal.x < -0.99);
    assert!(scene.polygons[2].normal.x > 0.99 && scene.polygons[3].normal.x > 0.99);
    let mut s = settings(&scene, Variant::HybridClamp);
    s.accel = miprad::radiosity::solver::Acceleration::Plain;
    s.closure = false;
    s.hierarchy.shooter_size = 1.0;
    s.hierarchy.strong_fraction = 0.0;
    s.hierarchy.near_fraction = 0.0;
    s.shots = Some(5);
    let gpu = gpu();
    let solved = miprad::session::solve(&gpu, &scene, &s, |_| {}).unwrap();
    assert_clean(&gpu);
    let shots: Vec<(usize, u8)> = solved
        .report
        .history
        .iter()
        .map(|h| (h.polygon, h.level))
        .collect();
    assert_eq!(shots, [(0, 0), (1, 1), (1, 1), (1, 1), (1, 1)]);
    let h = &solved.hierarchy;
    let wall = &scene.polygons[1];
    // Per receiver: ours, the wall's leaves' transfer, and its four nodes' taken as uniform.
    let transfer = |p: usize| {
        let r = &scene.polygons[p];
        let c = NodeId::ROOT.centre(r);
        let parts: f64 = h
            .leaves(1)
            .map(|(leaf, b)| b[0] * point_to_polygon(c, r.normal, &leaf.corners(wall)))
            .sum();
        let nodes: f64 = NodeId::ROOT
            .children()
            .iter()
            .map(|&n| h.radiosity(1, n)[0] * point_to_polygon(c, r.normal, &n.corners(wall)))
            .sum();
        (h.radiosity(p, NodeId::ROOT)[0], 0.5 * parts, 0.5 * nodes)
    };
    let (up, down) = (transfer(2), transfer(3));
    let ours = up.0 / down.0;
    let parts = up.1 / down.1;
    let uniform = up.2 / down.2;
    println!("up over down: ours {ours:.5}, the parts' {parts:.5}, uniform nodes' {uniform:.5}");
    assert!(
        (uniform / parts - 1.0).abs() > 0.01,
        "the scene does not tell them apart"
    );
    assert!((ours / parts - 1.0).abs() < 3e-3, "{ours} against {parts}");
}

/// A two-sided sheet written as two faces back to back (z = 0, 1 x 1), between two unit
/// emitters 1 above and 1 below it facing it (rho 0, E = 1): each face sees only its emitter,
/// so its mean is `rho F E` with `F` Howell's C-11, as for one receiver: within 0.5 % without
/// the closure (measured 0.00 %). With it both faces read +0.96 %, as a one-sided face over
/// the same second emitter does (and +0.24 % with no second emitter): 1.5 %, and the two
/// faces within 0.1 % of each other. The faces would tie in the hemicube's depth test, each
/// one's back face as near as the other's front; the loader moves them apart and says so.
/// Before, the face drawn second lost the tie wherever they overlapped (a sheet's far side came
/// out 91 % dark in a closed box).
#[test]
fn a_two_sided_sheet_written_as_two_faces_receives_on_both_sides() {
    let dir = temp_dir("sheet");
    std::fs::write(
        dir.join("s.mtl"),
        "newmtl lamp\nKd 0 0 0\nKe 1 1 1\nnewmtl grey\nKd 0.5 0.5 0.5\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("s.obj"),
        "mtllib s.mtl\n\
         o top\nusemtl lamp\nv 0 0 1\nv 0 1 1\nv 1 1 1\nv 1 0 1\nf -4 -3 -2 -1\n\
         o up\nusemtl grey\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n\
         o down\nv 0 1 0\nv 1 1 0\nv 1 0 0\nv 0 0 0\nf -4 -3 -2 -1\n\
         o bottom\nusemtl lamp\nv 0 0 -1\nv 1 0 -1\nv 1 1 -1\nv 0 1 -1\nf -4 -3 -2 -1\n",
    )
    .unwrap();
    let loaded = Scene::load(&dir.join("s.obj")).unwrap();
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| w.kind == miprad::scene::WarningKind::BackToBack),
        "{:?}",
        loaded.warnings
    );
    let exact = 0.5 * closed_form::parallel_rectangles(1.0, 1.0, 1.0);
    let gpu = gpu();
    for (closure, tol) in [(false, 0.005), (true, 0.015)] {
        let mut s = SolveSettings::for_scene(&loaded);
        s.closure = closure;
        let scene = miprad::session::mesh(&loaded, &s);
        let means = solve_means(&gpu, &scene, &s);
        assert_clean(&gpu);
        let (up, down) = (mean_of(&means, "up")[0], mean_of(&means, "down")[0]);
        println!("closure {closure}: up {up}, down {down}, exact {exact}");
        for b in [up, down] {
            assert!(
                (b / exact - 1.0).abs() < tol,
                "closure {closure}: {b} against {exact}"
            );
        }
        assert!(
            (up / down - 1.0).abs() < 1e-3,
            "closure {closure}: {up} against {down}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
