//! The depth pre-pass changes no pixel: every shot rendered with it (depth first, then the
//! analytic shader at depth `EQUAL`) and without it (one pass, the shader on every rasterised
//! fragment) reads back the same RGBA32F bits, whole and culled as the solver draws it, for
//! several shooters (emitters, other polygons, sub-nodes) and resolutions, on the shipped
//! scenes and on exact depth ties (coincident polygons, a back face on a front face). The
//! solver draws the pre-pass only from `PREPASS_FROM` up; here it is drawn at every resolution.
//!
//! Nor do the per-face lists: a culled shot, whose faces each draw only the polygons that can
//! reach them, reads back the same bits as the same culling with every kept polygon drawn on
//! every face.
//!
//! A polygon cut into strips is drawn whole (its draw unit) and its pixels name the pieces as
//! the pieces drawn one by one do, to the rounding of the edges the whole polygon no longer has.

mod common;

use common::*;
use miprad::radiosity::cull::Culling;
use miprad::radiosity::hemicube::{Hemicube, Shot};
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;

/// The seed of the random quads (heavy overdraw).
const QUADS_SEED: u64 = 0x5EED_D3F7;

/// A shipped scene as `solve` meshes it.
fn shipped(name: &str) -> Scene {
    let path = format!("{}/scenes/{name}/{name}.obj", env!("CARGO_MANIFEST_DIR"));
    let loaded = Scene::load(std::path::Path::new(&path)).unwrap();
    miprad::session::mesh(&loaded, &SolveSettings::for_scene(&loaded))
}

/// Shots of every emitter's root, of `others` polygons spread over the scene, and of a
/// level-2 sub-node of the first emitter, each at every resolution of `resolutions`.
fn shots(scene: &Scene, others: usize, resolutions: &[u32]) -> Vec<Shot> {
    let n = scene.polygons.len();
    let emitters: Vec<usize> = (0..n).filter(|&p| scene.polygons[p].is_emitter()).collect();
    let mut polygons = emitters.clone();
    polygons.extend((0..others).map(|k| (2 * k + 1) * n / (2 * others)));
    polygons.sort_unstable();
    polygons.dedup();
    let mut out = Vec::new();
    for &res in resolutions {
        for &p in &polygons {
            out.push(root_shot(scene, p, res));
        }
        if let Some(&e) = emitters.first() {
            let poly = &scene.polygons[e];
            let node = NodeId::new(2, 1, 2);
            out.push(Shot::of_node(e, poly, node, node.area(poly), res));
        }
    }
    out
}

/// The pixels of one render, whole (`culled` false) or after the solver's culling.
fn pixels(session: &mut Session, scene: &Scene, shot: &Shot, culled: bool) -> Vec<[u32; 4]> {
    if culled {
        let culling = Culling::for_shot(scene, shot, 1e-7 * scene.diagonal());
        pixels_with(session, shot, Some(&culling))
    } else {
        pixels_with(session, shot, None)
    }
}

/// The pixels of one render with `culling` (`None`: whole).
fn pixels_with(session: &mut Session, shot: &Shot, culling: Option<&Culling>) -> Vec<[u32; 4]> {
    let hemicube = session.solver.hemicube_mut();
    let readback = match culling {
        Some(c) => hemicube.render_culled(shot, c).unwrap(),
        None => hemicube.render(shot).unwrap(),
    };
    readback
        .pixels
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect()
}

/// `culling` with every kept polygon drawn on every face it draws.
fn every_polygon_on_every_face(culling: &Culling) -> Culling {
    let mut all = culling.clone();
    for list in &mut all.face_polygons {
        if !list.is_empty() {
            *list = culling.polygons.clone();
        }
    }
    all
}

/// Renders every shot with and without the pre-pass, whole and culled, and asserts the
/// read-back bits equal; returns how many pixels were seen (non-zero) in all.
fn assert_identical(name: &str, scene: &Scene, shots: &[Shot]) -> usize {
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(scene);
    s.max_res = shots.iter().map(|s| s.res).max().unwrap();
    s.min_res = s.max_res.min(SolveSettings::DEFAULT_MIN_RES);
    s.depth_prepass = true;
    let mut with = Session::new(&gpu, scene, &s).unwrap();
    with.solver.hemicube_mut().set_prepass_from(0);
    s.depth_prepass = false;
    let mut without = Session::new(&gpu, scene, &s).unwrap();
    assert!(with.solver.hemicube().depth_prepass());
    assert!(!without.solver.hemicube().depth_prepass());
    let mut seen = 0;
    let mut narrowed = 0;
    for shot in shots {
        // Per-face lists against every kept polygon on every face, with and without the
        // pre-pass.
        let culling = Culling::for_shot(scene, shot, 1e-7 * scene.diagonal());
        let wide = every_polygon_on_every_face(&culling);
        narrowed += (0..5)
            .map(|f| wide.face_polygons[f].len() - culling.face_polygons[f].len())
            .sum::<usize>();
        for session in [&mut with, &mut without] {
            let a = pixels_with(session, shot, Some(&culling));
            let b = pixels_with(session, shot, Some(&wide));
            let differ = (0..a.len()).filter(|&i| a[i] != b[i]).count();
            assert_eq!(
                differ, 0,
                "{name}: shooter {} node {:?} R {}: {differ} pixels differ between per-face lists and every polygon on every face",
                shot.polygon, shot.node, shot.res
            );
        }
        for culled in [false, true] {
            let a = pixels(&mut with, scene, shot, culled);
            let b = pixels(&mut without, scene, shot, culled);
            assert_eq!(a.len(), b.len());
            let differ: Vec<usize> = (0..a.len()).filter(|&i| a[i] != b[i]).collect();
            assert!(
                differ.is_empty(),
                "{name}: shooter {} node {:?} R {} culled {culled}: {} of {} pixels differ, first at {}: {:?} with the pre-pass, {:?} without",
                shot.polygon,
                shot.node,
                shot.res,
                differ.len(),
                a.len(),
                differ[0],
                a[differ[0]],
                b[differ[0]]
            );
            seen += a.iter().filter(|p| p[0] != 0).count();
        }
    }
    assert_clean(&gpu);
    eprintln!(
        "{name}: {} shots x whole/culled, {seen} pixels seen, all identical; the per-face lists left out {narrowed} polygon draws",
        shots.len()
    );
    seen
}

#[test]
fn the_cornell_box_renders_the_same_bits_with_and_without_the_prepass() {
    let scene = shipped("cornell");
    let seen = assert_identical("cornell", &scene, &shots(&scene, 4, &[64, 130, 256]));
    assert!(seen > 100_000);
}

#[test]
fn the_room_renders_the_same_bits_with_and_without_the_prepass() {
    let scene = shipped("room");
    let seen = assert_identical("room", &scene, &shots(&scene, 3, &[96, 256]));
    assert!(seen > 100_000);
}

// The hall's columns stand on its floor: fragments tie at the nearest depth along their
// bases, where one pass keeps the first drawn and the colour draw after a pre-pass, at
// EQUAL, would keep the last, but for drawing the triangles in reverse.
#[test]
fn the_hall_renders_the_same_bits_with_and_without_the_prepass() {
    let scene = shipped("hall");
    let seen = assert_identical("hall", &scene, &shots(&scene, 3, &[64, 256]));
    assert!(seen > 100_000);
}

#[test]
fn scenes_built_in_code_render_the_same_bits_with_and_without_the_prepass() {
    let mut room = closed_box([1.0, 1.5, 0.7], 0.5, 0.0);
    room.polygons[1].emission = [2.0; 3];
    assert_identical("closed box", &room, &shots(&room, 6, &[8, 64, 256]));
    let squares = parallel_squares(0.5);
    assert_identical(
        "parallel squares",
        &squares,
        &shots(&squares, 2, &[32, 256]),
    );
    // Quads crossing each other and each other's horizons, heavy overdraw.
    let quads = random_quads(300, &mut xorshift(QUADS_SEED));
    assert_identical("random quads", &quads, &shots(&quads, 6, &[64, 256]));
    let stacked = stacked_floors(4);
    assert_identical("stacked floors", &stacked, &shots(&stacked, 2, &[64, 256]));
}

/// A unit lamp at z = 1 facing down over `layers` wide floors stacked below it, the nearest
/// drawn last: one pass shades every layer of nearly every pixel, a pre-pass only the top one.
fn stacked_floors(layers: usize) -> Scene {
    let lamp = [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]];
    let mut polygons = vec![quad(lamp, 0.0, 1.0, 0)];
    let mut names = vec!["lamp".to_string()];
    for k in 0..layers {
        let z = 0.5 * (k + 1) as f64 / (layers + 1) as f64;
        let c = [
            [-20., -20., z],
            [21., -20., z],
            [21., 21., z],
            [-20., 21., z],
        ];
        polygons.push(quad(c, 0.5, 0.0, k + 1));
        names.push(format!("floor {k}"));
    }
    Scene::from_polygons("stacked floors", polygons, names)
}

/// A unit lamp at z = 1 facing down over two unit quads at z = 0, `first` drawn first.
fn lamp_over(name: &str, first: [[f64; 3]; 4], second: [[f64; 3]; 4]) -> Scene {
    let lamp = [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]];
    let polygons = vec![
        quad(lamp, 0.0, 1.0, 0),
        quad(first, 0.5, 0.0, 1),
        quad(second, 0.5, 0.0, 2),
    ];
    Scene::from_polygons(
        name,
        polygons,
        vec!["lamp".into(), "first".into(), "second".into()],
    )
}

// Exact ties: the receiver twice at the same place (the first drawn wins in one pass), and a
// back face drawn first on a front face (it wins, writing "nothing"), both under the lamp.
#[test]
fn exact_depth_ties_go_to_the_first_drawn_as_in_one_pass() {
    let floor = [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]];
    let mut back = floor;
    back.reverse();
    let back_first = lamp_over("back face first", back, floor);
    let twins = lamp_over("twins", floor, floor);
    let shots: Vec<Shot> = [16, 64, 256].map(|r| root_shot(&twins, 0, r)).into();
    // The back face ties with the floor everywhere and wins, whole and culled alike (back
    // faces are not left out: they occlude), so nothing is seen, with the pre-pass or without.
    assert_eq!(assert_identical("back face first", &back_first, &shots), 0);
    assert!(assert_identical("twins", &twins, &shots) > 0);
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(&twins);
    s.max_res = 64;
    let mut with = Session::new(&gpu, &twins, &s).unwrap();
    let ids = pixels(&mut with, &twins, &root_shot(&twins, 0, 64), false);
    assert!(ids.iter().any(|p| f32::from_bits(p[0]) == 2.0));
    assert!(
        ids.iter().all(|p| f32::from_bits(p[0]) != 3.0),
        "the second twin won a tie"
    );
    let mut with = Session::new(&gpu, &back_first, &s).unwrap();
    let ids = pixels(
        &mut with,
        &back_first,
        &root_shot(&back_first, 0, 64),
        false,
    );
    assert!(
        ids.iter().all(|p| p[0] == 0),
        "the floor won a tie with the back face drawn first"
    );
    assert_clean(&gpu);
}

// The floor shader stays one pass whatever the setting (its shader costs less than a
// pre-pass), and renders.
#[test]
fn the_floor_shader_draws_no_prepass() {
    let scene = parallel_squares(0.5);
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(&scene);
    s.floor_shader = true;
    assert!(s.depth_prepass);
    let mut floor = Session::new(&gpu, &scene, &s).unwrap();
    assert!(!floor.solver.hemicube().depth_prepass());
    let ids = pixels(&mut floor, &scene, &root_shot(&scene, 0, 64), true);
    assert!(ids.iter().any(|p| f32::from_bits(p[0]) == 2.0));
    assert_clean(&gpu);
}

/// The raster time (the GPU timestamps around the whole render pass) of `shot` culled as the
/// solver draws it.
fn raster_s(session: &mut Session, scene: &Scene, shot: &Shot) -> f64 {
    let culling = Culling::for_shot(scene, shot, 1e-7 * scene.diagonal());
    let hemicube = session.solver.hemicube_mut();
    hemicube
        .render_culled(shot, &culling)
        .unwrap()
        .timing
        .raster_s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

// Timings only printed (the machine is shared and noisy): the pre-pass, one pass and the
// floor shader on the same shots, each shot rendered by the three in a row so that load from
// elsewhere hits them alike. Random quads overdraw heavily, 16 stacked floors (drawn far to
// near) 16-fold.
#[test]
#[ignore = "benchmark: ~1 min on lavapipe"]
fn prepass_raster_time_against_one_pass_and_the_floor() {
    let gpu = gpu();
    let quads = random_quads(3000, &mut xorshift(QUADS_SEED));
    // The stacked floors from the lamp only (its root and a sub-node, five times each): a
    // floor's shot sees only the next one up.
    for (name, scene, others, repeat) in [
        ("random quads", quads, 20, 1),
        ("16 stacked floors", stacked_floors(16), 0, 5),
        ("room", shipped("room"), 20, 1),
        ("hall", shipped("hall"), 20, 1),
    ] {
        let once = shots(&scene, others, &[256]);
        let shots: Vec<Shot> = (0..repeat).flat_map(|_| once.iter().cloned()).collect();
        let mut s = SolveSettings::for_scene(&scene);
        let mut with = Session::new(&gpu, &scene, &s).unwrap();
        s.depth_prepass = false;
        let mut without = Session::new(&gpu, &scene, &s).unwrap();
        s.floor_shader = true;
        let mut floor = Session::new(&gpu, &scene, &s).unwrap();
        for session in [&mut with, &mut without, &mut floor] {
            session.warm_up().unwrap();
        }
        let (mut new, mut old, mut base) = (Vec::new(), Vec::new(), Vec::new());
        for shot in &shots {
            new.push(raster_s(&mut with, &scene, shot));
            old.push(raster_s(&mut without, &scene, shot));
            base.push(raster_s(&mut floor, &scene, shot));
        }
        let ratio = |a: &[f64], b: &[f64]| median(a.iter().zip(b).map(|(x, y)| x / y).collect());
        eprintln!(
            "{name}: median raster at R 256 over {} shots: pre-pass {:.2} ms, one pass {:.2} ms, floor {:.2} ms; median per-shot ratio one pass / pre-pass {:.2}, pre-pass / floor {:.2}, one pass / floor {:.2}",
            shots.len(),
            median(new.clone()) * 1e3,
            median(old.clone()) * 1e3,
            median(base.clone()) * 1e3,
            ratio(&old, &new),
            ratio(&new, &base),
            ratio(&old, &base)
        );
    }
    assert_clean(&gpu);
}

/// What differs between two read-backs `a` and `b` of one shot.
#[derive(Default)]
struct PieceDiff {
    /// Pixels either sees.
    seen: usize,
    /// Of those, naming another polygon.
    polygon: usize,
    /// Of the same polygon, another node.
    node: usize,
    /// Where polygon and node agree: the form factors' summed absolute difference, and their
    /// sum (what the decode adds up per node).
    ff_diff: f64,
    ff_sum: f64,
}

impl PieceDiff {
    fn add(&mut self, a: &[[u32; 4]], b: &[[u32; 4]]) {
        for (p, q) in a.iter().zip(b) {
            if p[0] == 0 && q[0] == 0 {
                continue;
            }
            self.seen += 1;
            if p[0] != q[0] {
                self.polygon += 1;
            } else if p[1] != q[1] || p[2] != q[2] {
                self.node += 1;
            } else {
                let (x, y) = (f32::from_bits(p[3]) as f64, f32::from_bits(q[3]) as f64);
                self.ff_diff += (x - y).abs();
                self.ff_sum += x.abs().max(y.abs());
            }
        }
    }
}

/// A polygon the loader cut into strips is drawn whole, its fragments naming the piece they
/// fall in; drawn piece by piece instead (the scene's cuts dropped: every piece its own
/// outline, the uncut neighbours with their stitches, as the pass drew them before) the pixels
/// must name the same pieces, nodes and form factors. They are not bit for bit the same: the
/// pieces' shared edges and the stitched fans put triangle edges where the whole polygon has
/// none, so a pixel centre on such an edge rounds either way, and a 2 x 2 quad straddling
/// one can pick another mip level; and the form factor's node centre comes from the unit's
/// corners instead of the piece's, which moves it by f32 rounding (a relative 1e-7 of the
/// scene), so a grazing receiver's tiny factor moves by up to a few 1e-3 of itself. Bounds: the
/// polygon differs on at most 0.1 % of the pixels seen, the node on at most 0.2 %, and where
/// both agree the form factors summed as the decode sums them within 1e-5.
fn assert_pieces_as_drawn_alone(name: &str, scene: &Scene, shots: &[Shot]) {
    assert!(!scene.cuts.is_empty(), "{name} has no cut polygon");
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(scene);
    s.max_res = shots.iter().map(|s| s.res).max().unwrap();
    s.min_res = s.max_res.min(SolveSettings::DEFAULT_MIN_RES);
    let mut alone = scene.clone();
    alone.cuts.clear();
    assert_eq!(alone.draw_units().len(), scene.polygons.len());
    let mut whole = Session::new(&gpu, scene, &s).unwrap();
    let mut pieces = Session::new(&gpu, &alone, &s).unwrap();
    let mut d = PieceDiff::default();
    for shot in shots {
        for culled in [false, true] {
            let a = pixels(&mut whole, scene, shot, culled);
            let b = pixels(&mut pieces, &alone, shot, culled);
            d.add(&a, &b);
        }
    }
    assert_clean(&gpu);
    let pf = d.polygon as f64 / d.seen as f64;
    let nf = d.node as f64 / d.seen as f64;
    let ff = d.ff_diff / d.ff_sum;
    eprintln!(
        "{name}: {} shots x whole/culled, {} pixels seen; another polygon on {} ({:.4} %), another node on {} ({:.4} %), summed form factor within {ff:.2e}",
        shots.len(),
        d.seen,
        d.polygon,
        100.0 * pf,
        d.node,
        100.0 * nf
    );
    assert!(d.seen > 100_000, "{name}: {} pixels seen", d.seen);
    assert!(pf <= 1e-3, "{name}: another polygon on {:.4} %", 100.0 * pf);
    assert!(nf <= 2e-3, "{name}: another node on {:.4} %", 100.0 * nf);
    assert!(ff <= 1e-5, "{name}: summed form factor off by {ff:.2e}");
}

#[test]
fn a_cut_polygon_drawn_whole_names_its_pieces_as_if_each_were_drawn_alone() {
    for name in ["room", "hall"] {
        let scene = shipped(name);
        assert_pieces_as_drawn_alone(name, &scene, &shots(&scene, 4, &[64, 256]));
    }
}
