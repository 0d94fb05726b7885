//! A batch of shots drawn into tiles of one attachment in one submission reads back, shot by
//! shot, the pixels of each shot rendered alone, to the rasteriser's rounding of where a tile
//! sits ([`assert_scene`] says what that moves and bounds it): culled as the solver draws it
//! and whole, with and without the depth pre-pass, for shooters all over the shipped scenes
//! and scenes built in code, at resolutions the attachment tiles (R 64 at a largest R of 256:
//! sixteen tiles, four to a row). And a batch the attachment cannot hold, or of mixed
//! resolutions, is refused with an error.

mod common;

use common::*;
use miprad::radiosity::cull::Culling;
use miprad::radiosity::hemicube::{pixel_count, Hemicube, Shot};
use miprad::radiosity::node::NodeId;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;

/// A shipped scene as `solve` meshes it.
fn shipped(name: &str) -> Scene {
    let path = format!("{}/scenes/{name}/{name}.obj", env!("CARGO_MANIFEST_DIR"));
    let loaded = Scene::load(std::path::Path::new(&path)).unwrap();
    miprad::session::mesh(&loaded, &SolveSettings::for_scene(&loaded))
}

/// `count` shots at `res` spread over the scene's polygons (emitters first), alternating
/// roots and a level-1 sub-node.
fn shots(scene: &Scene, count: usize, res: u32) -> Vec<Shot> {
    let n = scene.polygons.len();
    let mut polygons: Vec<usize> = (0..n).filter(|&p| scene.polygons[p].is_emitter()).collect();
    polygons.extend((0..count).map(|k| (2 * k + 1) * n / (2 * count)));
    polygons.truncate(count);
    polygons
        .iter()
        .enumerate()
        .map(|(k, &p)| {
            let poly = &scene.polygons[p];
            if k % 2 == 0 {
                root_shot(scene, p, res)
            } else {
                let node = NodeId::new(1, 1, 0);
                Shot::of_node(p, poly, node, node.area(poly), res)
            }
        })
        .collect()
}

fn bits(p: &[[f32; 4]]) -> Vec<[u32; 4]> {
    p.iter().map(|q| q.map(f32::to_bits)).collect()
}

/// What differs between a batch's tiles and its shots alone.
#[derive(Default)]
struct TileDiff {
    /// Pixels either sees.
    seen: usize,
    /// Of those, naming another polygon or node (ID channels differ).
    other_node: usize,
    /// Naming the same node, with another form factor.
    other_value: usize,
    /// The largest share of one shot's seen pixels naming another node.
    worst_shot: f64,
}

/// Renders `shots` as one batch and one by one, culled (`culled`) or whole, and adds up where
/// the pixels differ.
fn compare_batch(
    d: &mut TileDiff,
    session: &mut Session,
    scene: &Scene,
    shots: &[Shot],
    culled: bool,
) {
    let batch: Vec<(Shot, Option<Culling>)> = shots
        .iter()
        .map(|s| {
            let c = culled.then(|| Culling::for_shot(scene, s, 1e-7 * scene.diagonal()));
            (s.clone(), c)
        })
        .collect();
    let hemicube = session.solver.hemicube_mut();
    assert!(hemicube.batch_capacity(shots[0].res) >= shots.len());
    let mut out = Vec::new();
    hemicube.render_batch(&batch, &mut out).unwrap();
    let n = pixel_count(shots[0].res);
    assert_eq!(out.len(), shots.len() * n);
    let batched = bits(&out);
    for (k, (shot, culling)) in batch.iter().enumerate() {
        let alone = match culling {
            Some(c) => hemicube.render_culled(shot, c).unwrap(),
            None => hemicube.render(shot).unwrap(),
        };
        let alone = bits(alone.pixels);
        let tile = &batched[k * n..(k + 1) * n];
        let (mut seen, mut other) = (0, 0);
        for (a, b) in tile.iter().zip(&alone) {
            if a[0] == 0 && b[0] == 0 {
                continue;
            }
            seen += 1;
            if a[..3] != b[..3] {
                other += 1;
            } else if a[3] != b[3] {
                d.other_value += 1;
            }
        }
        d.seen += seen;
        d.other_node += other;
        d.worst_shot = d.worst_shot.max(other as f64 / seen.max(1) as f64);
    }
}

/// Every resolution that tiles, with and without the pre-pass (drawn at every resolution
/// here), culled and whole. Where a tile's pixel names the node the shot alone names there,
/// its form factor is the same bits (the shader never reads where its tile is). The node
/// differs where the viewport's offset moves a vertex's window coordinate by a rounding of
/// the float addition, which the rasteriser's 1/256-pixel snap can carry to the other side of
/// a pixel centre: an edge pixel, or, where two polygons lie in one plane and tie at depth,
/// the stretch of the tie that the moved edge decides (the room's coplanar panels). Bounds:
/// at most 0.3 % of the pixels seen over all batches (measured 0.001-0.2 %), and at most 5 % of
/// one shot's (measured 3.1 %, the room's ties).
fn assert_scene(name: &str, scene: &Scene) {
    let gpu = gpu();
    let mut d = TileDiff::default();
    for prepass in [false, true] {
        let mut s = SolveSettings::for_scene(scene);
        s.max_res = 256;
        s.depth_prepass = prepass;
        let mut session = Session::new(&gpu, scene, &s).unwrap();
        session.solver.hemicube_mut().set_prepass_from(0);
        for (res, count) in [(64, 16), (128, 4), (32, 7)] {
            let shots = shots(scene, count, res);
            assert_eq!(shots.len(), count, "{name}: too few polygons");
            for culled in [true, false] {
                compare_batch(&mut d, &mut session, scene, &shots, culled);
            }
        }
    }
    assert_clean(&gpu);
    let share = d.other_node as f64 / d.seen as f64;
    eprintln!(
        "{name}: {} pixels seen; another node on {} ({:.3} %, at most {:.2} % of one shot), the same node with another value on {}",
        d.seen,
        d.other_node,
        100.0 * share,
        100.0 * d.worst_shot,
        d.other_value
    );
    assert!(d.seen > 10_000, "{name}: only {} pixels seen", d.seen);
    assert_eq!(
        d.other_value, 0,
        "{name}: a node's form factor moved with its tile"
    );
    assert!(
        share <= 3e-3,
        "{name}: another node on {:.3} %",
        100.0 * share
    );
    assert!(
        d.worst_shot <= 0.05,
        "{name}: one shot {:.2} %",
        100.0 * d.worst_shot
    );
}

#[test]
fn a_batch_of_shipped_scene_shots_reads_back_each_shot_alone() {
    for name in ["cornell", "room"] {
        assert_scene(name, &shipped(name));
    }
}

#[test]
fn a_batch_of_built_scene_shots_reads_back_each_shot_alone() {
    let mut room = closed_box([1.0, 1.5, 0.7], 0.5, 0.0);
    room.polygons[1].emission = [2.0; 3];
    // Five coincident boxes (30 polygons, exact depth ties everywhere), enough for 16 shooters.
    let mut big = room.clone();
    for k in 0..4 {
        big.polygons.extend(room.polygons.iter().map(|p| {
            let mut q = p.clone();
            q.object += 6 * (k + 1);
            q
        }));
    }
    let names = (0..big.polygons.len()).map(|i| format!("p{i}")).collect();
    let big = Scene::from_polygons("five boxes", big.polygons, names);
    assert_scene("five coincident boxes", &big);
    let quads = random_quads(300, &mut xorshift(0x5EED_D3F7));
    assert_scene("random quads", &quads);
}

#[test]
fn a_batch_that_does_not_fit_or_mixes_resolutions_is_refused() {
    let scene = parallel_squares(0.5);
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(&scene);
    s.max_res = 256;
    let mut session = Session::new(&gpu, &scene, &s).unwrap();
    let hemicube = session.solver.hemicube_mut();
    assert_eq!(hemicube.batch_capacity(256), 1);
    assert_eq!(hemicube.batch_capacity(128), 4);
    assert_eq!(hemicube.batch_capacity(64), 16);
    assert_eq!(hemicube.batch_capacity(100), 4);
    let at = |res| (root_shot(&scene, 0, res), None);
    let mut out = Vec::new();
    let e = hemicube
        .render_batch(&[at(128), at(128), at(128), at(128), at(128)], &mut out)
        .unwrap_err();
    assert!(e.to_string().contains("holds 4"), "{e}");
    let e = hemicube
        .render_batch(&[at(64), at(128)], &mut out)
        .unwrap_err();
    assert!(e.to_string().contains("at R = 128"), "{e}");
    assert!(out.is_empty());
    hemicube.render_batch(&vec![at(128); 4], &mut out).unwrap();
    assert_eq!(out.len(), 4 * pixel_count(128));
    assert!(out.iter().any(|p| p[0] == 2.0));
    assert_clean(&gpu);
}

// Drawing ahead: a batch submitted and collected later reads back what the same batch drawn
// and waited on at once does, bit for bit (the same tiles), though a shot drawn alone ran
// between the two (on the other slot), which itself reads back as it does with nothing in
// flight. One batch in flight at a time; collecting none is refused.
#[test]
fn a_batch_drawn_ahead_reads_back_as_one_waited_on_and_a_shot_alone_meanwhile_is_unchanged() {
    let scene = shipped("room");
    let gpu = gpu();
    let mut s = SolveSettings::for_scene(&scene);
    s.max_res = 256;
    let mut session = Session::new(&gpu, &scene, &s).unwrap();
    let hemicube = session.solver.hemicube_mut();
    assert!(hemicube.draws_ahead());
    let batch: Vec<(Shot, Option<Culling>)> = shots(&scene, 16, 64)
        .into_iter()
        .map(|s| {
            let c = Culling::for_shot(&scene, &s, 1e-7 * scene.diagonal());
            (s, Some(c))
        })
        .collect();
    let alone = &batch[3];
    let alone_culling = alone.1.as_ref().unwrap();
    let mut waited = Vec::new();
    hemicube.render_batch(&batch, &mut waited).unwrap();
    let quiet = bits(
        hemicube
            .render_culled(&alone.0, alone_culling)
            .unwrap()
            .pixels,
    );

    hemicube.submit_batch(&batch).unwrap();
    let e = hemicube.submit_batch(&batch).unwrap_err();
    assert!(e.to_string().contains("in flight"), "{e}");
    let meanwhile = bits(
        hemicube
            .render_culled(&alone.0, alone_culling)
            .unwrap()
            .pixels,
    );
    let mut ahead = Vec::new();
    hemicube.collect_batch(&mut ahead).unwrap();
    assert_eq!(bits(&ahead), bits(&waited));
    assert_eq!(meanwhile, quiet);
    assert!(quiet.iter().any(|p| p[0] != 0));
    let e = hemicube.collect_batch(&mut ahead).unwrap_err();
    assert!(e.to_string().contains("no batch in flight"), "{e}");
    assert_clean(&gpu);
}
