//! Solution files without a device: solves driven by the fake hemicube are saved, read back
//! and resumed; damaged files are refused with the error that names what is wrong.

use super::*;
use crate::radiosity::decode::LINK_LEVELS;
use crate::radiosity::fake::{pixel, FakeHemicube, Grid};
use crate::radiosity::node::NodeId;
use glam::DVec3;

/// Resolution of every fake shot (`min_res = max_res`).
const R: u32 = 8;

fn quad(c: [[f64; 3]; 4], rho: Rgb, e: Rgb, object: usize) -> Polygon {
    let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
    Polygon::new(&c, rho, e, object)
}

/// An emitting ceiling over a floor, a wall between them, and a triangle with a stitch.
fn scene() -> Scene {
    let mut tri = Polygon::new(
        &[
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(0.5, 1.0, 1.0),
        ],
        [0.3, 0.4, 0.5],
        [0.0; 3],
        3,
    );
    tri.stitches.push(DVec3::new(0.5, 1.0, 0.0));
    Scene::from_polygons(
        "saved",
        vec![
            quad(
                [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
                [0.2; 3],
                [1.0, 2.0, 4.0],
                0,
            ),
            quad(
                [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
                [0.5, 0.25, 0.75],
                [0.0; 3],
                1,
            ),
            quad(
                [[0., 0., 0.], [0., 0., 1.], [1., 0., 1.], [1., 0., 0.]],
                [0.6; 3],
                [0.0; 3],
                2,
            ),
            tri,
        ],
        vec![
            "ceiling".into(),
            "floor".into(),
            "wall".into(),
            "gable".into(),
        ],
    )
}

fn settings(scene: &Scene) -> SolveSettings {
    let mut s = SolveSettings::for_scene(scene);
    s.hierarchy.patch_size = 0.25;
    s.hierarchy.shooter_size = 0.0;
    s.hierarchy.max_aspect = 0.0;
    s.variant = Variant::Analytic;
    s.max_res = R;
    s.min_res = R;
    s
}

/// A fake whose shot of polygon `p` shows the four level-1 nodes of polygon `p + 1` on the
/// top face (so receivers hold dI at a level below their root, and push-pulls matter) and
/// the root of polygon `p + 2` on the side faces.
fn fake(count: usize) -> FakeHemicube<'static> {
    FakeHemicube::from_fn(R, move |shot: &Shot| {
        let (q, w) = ((shot.polygon + 1) % count, (shot.polygon + 2) % count);
        let mut g = Grid::new(shot.res);
        let r = shot.res;
        g.fill(r..3 * r, 0..r, pixel(w, NodeId::ROOT, 0.03));
        for (i, j) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let ff = 0.02 + 0.01 * (i + 2 * j) as f32;
            g.fill(
                i * r / 2..(i + 1) * r / 2,
                j * r / 2..(j + 1) * r / 2,
                pixel(q, NodeId::new(1, i, j), ff),
            );
        }
        g
    })
}

use crate::radiosity::hemicube::Shot;

/// A solver of `scene` with the fake, which draws ahead where `s` asks for it.
fn solver<'s>(scene: &'s Scene, s: &SolveSettings) -> Solver<'s, FakeHemicube<'static>> {
    let h = Hierarchy::new(scene, &s.hierarchy).unwrap();
    let mut f = fake(scene.polygons.len());
    if s.draw_ahead {
        f = f.drawing_ahead();
    }
    Solver::new(scene, h, f, s.clone()).unwrap()
}

fn solved(scene: &Scene, s: &SolveSettings, shots: usize) -> Solution {
    let mut s = s.clone();
    s.shots = Some(shots);
    let mut solver = solver(scene, &s);
    if s.draw_ahead {
        // Every shot of this small scene carries more than a 64th of the first's power, so
        // nothing would be drawn ahead: as if a far stronger shot had come first.
        solver.assume_first_shot_power(1e9);
    }
    solver.run(|_| {}).unwrap();
    assert_eq!(solver.history.len(), shots);
    Solution::capture(&solver)
}

/// The first solve of `from` shots or more that stops with a shot chosen ahead of its last
/// ([`SolveSettings::draw_ahead`]), and its shot count.
fn solved_with_chosen(scene: &Scene, s: &SolveSettings, from: usize) -> (usize, Solution) {
    (from..from + 40)
        .map(|n| (n, solved(scene, s, n)))
        .find(|(_, sol)| !sol.solver.chosen.is_empty())
        .expect("a stop with a shot chosen ahead")
}

fn bits(v: &[Rgb]) -> Vec<[u64; 3]> {
    v.iter().map(|c| c.map(f64::to_bits)).collect()
}

#[test]
fn a_file_round_trips_bit_exactly() {
    let scene = scene();
    let mut s = settings(&scene);
    s.accel = Acceleration::Relax;
    s.until = Some(1e-9);
    let (n, sol) = solved_with_chosen(&scene, &s, 7);
    assert!(
        sol.hierarchy.dirty.iter().any(|&d| d),
        "some polygon holds pending dI"
    );
    assert!(sol.solver.reference_power.is_some());
    let bytes = sol.to_bytes();
    let back = Solution::from_bytes(&bytes).unwrap();
    assert_eq!(back.to_bytes(), bytes);
    assert_eq!(bits(&back.hierarchy.b), bits(&sol.hierarchy.b));
    assert_eq!(bits(&back.hierarchy.db), bits(&sol.hierarchy.db));
    assert_eq!(bits(&back.hierarchy.di), bits(&sol.hierarchy.di));
    assert_eq!(back.hierarchy, sol.hierarchy);
    assert_eq!(back.polygons, sol.polygons);
    assert_eq!(back.stop, Some(StopReason::Shots));
    assert_eq!(
        back.unshot_fraction.to_bits(),
        sol.unshot_fraction.to_bits()
    );
    let (a, b) = (&back.solver, &sol.solver);
    assert_eq!(
        a.reference_power.map(f64::to_bits),
        b.reference_power.map(f64::to_bits)
    );
    assert_eq!(bits(&a.sent_returned), bits(&b.sent_returned));
    assert_eq!(a.history.len(), n);
    // The shot chosen ahead of the last, kept for a resumed solve.
    assert_eq!(b.chosen.len(), 1);
    assert_eq!(a.chosen, b.chosen);
    for (x, y) in a.history.iter().zip(&b.history) {
        // Every field but the links' level histogram and the refined count, which the format
        // does not keep.
        assert_eq!(x.decode.links_by_level, [0; LINK_LEVELS]);
        assert_eq!(x.decode.refined, 0);
        let mut y = y.clone();
        y.decode.links_by_level = [0; LINK_LEVELS];
        y.decode.refined = 0;
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
    }
    assert_eq!(
        serde_json::to_value(&back.settings).unwrap(),
        serde_json::to_value(&sol.settings).unwrap()
    );
    assert_eq!(&bytes[..8], &MAGIC);
}

#[test]
fn every_setting_survives_the_file() {
    let scene = scene();
    let mut s = settings(&scene);
    for (variant, acos, shots, until, overshoot) in [
        (Variant::Hemicube, AcosMode::Table, None, Some(0.25), true),
        (Variant::Hybrid, AcosMode::Exact, Some(3), None, false),
        (
            Variant::HybridClamp,
            AcosMode::Exact,
            Some(2),
            Some(0.5),
            false,
        ),
    ] {
        s.variant = variant;
        s.acos = acos;
        s.accel = if overshoot {
            Acceleration::Overshoot
        } else {
            Acceleration::Plain
        };
        s.closure = !overshoot;
        s.depth_prepass = overshoot;
        s.tolerance = overshoot.then_some(0.25);
        s.hierarchy.leave_out = !overshoot;
        s.lod_bias = -1.25;
        let mut sol = solved(&scene, &s, 2);
        sol.settings.shots = shots;
        sol.settings.until = until;
        let back = Solution::from_bytes(&sol.to_bytes()).unwrap();
        assert_eq!(
            serde_json::to_value(&back.settings).unwrap(),
            serde_json::to_value(&sol.settings).unwrap()
        );
    }
}

/// Solving N shots, saving, reading back and resuming to 2N equals solving 2N at once, to
/// the bit: the fake answers every shot alike, so any state the file lost would show.
#[test]
fn a_resumed_solve_continues_exactly() {
    let scene = scene();
    for (accel, ahead) in [
        Acceleration::Plain,
        Acceleration::Relax,
        Acceleration::Overshoot,
        Acceleration::Auto,
    ]
    .into_iter()
    .flat_map(|a| [(a, false), (a, true)])
    {
        let mut s = settings(&scene);
        s.accel = accel;
        s.until = Some(0.0);
        s.draw_ahead = ahead;
        // Drawing ahead, stopped where the next shot had been chosen before the last was
        // taken: the resumed solve takes that one first.
        let (n, half) = if ahead {
            solved_with_chosen(&scene, &s, 12)
        } else {
            (12, solved(&scene, &s, 12))
        };
        assert_eq!(half.solver.chosen.len(), usize::from(ahead), "{accel:?}");
        let half = Solution::from_bytes(&half.to_bytes()).unwrap();
        let whole = solved(&scene, &s, 2 * n);

        let mut resumed_settings = half.settings.clone();
        resumed_settings.shots = Some(2 * n);
        let mut resumed = solver(&scene, &resumed_settings);
        half.restore_into(&mut resumed).unwrap();
        assert_eq!(resumed.history.len(), n);
        resumed.run(|_| {}).unwrap();
        let again = Solution::capture(&resumed);
        // Everything but the push-pull seconds (a timing) is equal.
        let untimed = |h: &HierarchyState| HierarchyState {
            push_pull_s: 0.0,
            ..h.clone()
        };
        assert!(
            untimed(&again.hierarchy) == untimed(&whole.hierarchy),
            "{accel:?} {ahead}"
        );
        assert_eq!(
            bits(&again.hierarchy.b),
            bits(&whole.hierarchy.b),
            "{accel:?}"
        );
        assert_eq!(
            bits(&again.solver.sent_returned),
            bits(&whole.solver.sent_returned),
            "{accel:?}"
        );
        assert_eq!(again.shots(), 2 * n);
        let res = |s: &Solution| s.solver.history.iter().map(|r| r.res).collect::<Vec<_>>();
        assert_eq!(res(&again), res(&whole), "{accel:?}: resolutions");
        // Restoring twice is refused: the solver has shot.
        assert!(matches!(
            half.restore_into(&mut resumed),
            Err(SolutionError::Invalid { .. })
        ));
    }
}

fn sample() -> Vec<u8> {
    let scene = scene();
    let mut s = settings(&scene);
    s.accel = Acceleration::Relax;
    solved(&scene, &s, 5).to_bytes()
}

fn put_u64(bytes: &mut [u8], at: usize, v: u64) {
    bytes[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn wrong_magic_and_version_are_named() {
    let good = sample();
    let mut b = good.clone();
    b[1] = b'X';
    match Solution::from_bytes(&b) {
        Err(SolutionError::Magic { found }) => assert_eq!(found, b[..8].to_vec()),
        other => panic!("{other:?}"),
    }
    let text = SolutionError::Magic {
        found: b"P3\n4 4\n2".to_vec(),
    }
    .to_string();
    assert!(text.contains("not a miprad solution"), "{text}");
    // An older version (1: before the strong-shooter fraction) and a newer one.
    for v in [1, VERSION + 1] {
        let mut b = good.clone();
        b[8..12].copy_from_slice(&v.to_le_bytes());
        assert_eq!(
            Solution::from_bytes(&b).unwrap_err(),
            SolutionError::Version { found: v }
        );
        assert!(SolutionError::Version { found: v }
            .to_string()
            .contains(&format!("version {v}")));
    }
}

#[test]
fn a_chosen_shot_the_scene_cannot_hold_is_refused_on_restoring() {
    let scene = scene();
    let s = settings(&scene);
    let (_, sol) = solved_with_chosen(&scene, &s, 7);
    let bad = |f: &dyn Fn(&mut crate::radiosity::solver::ChosenShot)| {
        let mut b = sol.clone();
        f(&mut b.solver.chosen[0]);
        let mut fresh = solver(&scene, &b.settings);
        b.restore_into(&mut fresh).unwrap_err().to_string()
    };
    let polygons = scene.polygons.len();
    let e = bad(&|c| c.shooter.polygon = polygons);
    assert!(e.contains(&format!("names polygon {polygons}")), "{e}");
    let e = bad(&|c| c.shot.polygon = (c.shooter.polygon + 1) % polygons);
    assert!(e.contains("draws its hemicube from polygon"), "{e}");
    let e = bad(&|c| {
        c.shooter.node = NodeId::new(12, 0, 0);
        c.shot.node = c.shooter.node;
    });
    assert!(e.contains("at level 12"), "{e}");
    // Untouched, it restores.
    let mut fresh = solver(&scene, &sol.settings);
    sol.clone().restore_into(&mut fresh).unwrap();
}

#[test]
fn a_version_7_file_reads_as_one_without_chosen_shots() {
    let scene = scene();
    let mut s = settings(&scene);
    s.draw_ahead = false;
    let sol = solved(&scene, &s, 5);
    assert!(sol.solver.chosen.is_empty());
    let mut b = sol.to_bytes();
    b[8..12].copy_from_slice(&7u32.to_le_bytes());
    // The checksum covers the version.
    let n = b.len() - 8;
    let sum = fnv1a(&b[..n]);
    b[n..].copy_from_slice(&sum.to_le_bytes());
    let back = Solution::from_bytes(&b).unwrap();
    assert_eq!(back.hierarchy, sol.hierarchy);
    assert!(back.solver.chosen.is_empty());
    // Version 7 had no chosen shots: a count there is refused.
    let (_, ahead) = solved_with_chosen(&scene, &settings(&scene), 7);
    let mut b = ahead.to_bytes();
    b[8..12].copy_from_slice(&7u32.to_le_bytes());
    let n = b.len() - 8;
    let sum = fnv1a(&b[..n]);
    b[n..].copy_from_slice(&sum.to_le_bytes());
    assert!(matches!(
        Solution::from_bytes(&b),
        Err(SolutionError::Invalid { .. })
    ));
}

#[test]
fn truncation_names_the_section_it_ends_in() {
    let good = sample();
    let sol = Solution::from_bytes(&good).unwrap();
    let polygons = sol.polygons.len();
    let nodes = sol.hierarchy.b.len();
    let pending: usize = (0..polygons)
        .filter(|&p| sol.hierarchy.dirty[p])
        .map(|p| tree_size(sol.hierarchy.depth[p]))
        .sum();
    assert!(pending > 0);
    let polys_at = HEADER_BYTES + SETTINGS_BYTES + STATE_BYTES;
    let nodes_at = polys_at + polygons * POLYGON_BYTES;
    let pending_at = nodes_at + nodes * NODE_BYTES;
    let shots_at = pending_at + pending * PENDING_BYTES;
    let cases = [
        (0, "magic"),
        (5, "magic"),
        (10, "version"),
        (40, "header"),
        (HEADER_BYTES + 3, "settings"),
        (HEADER_BYTES + SETTINGS_BYTES + 1, "solver state"),
        (polys_at + POLYGON_BYTES + 2, "polygon table"),
        (nodes_at + 7, "node radiosity"),
        (pending_at + 30, "pending radiosity"),
        (shots_at + SHOT_BYTES, "shot history"),
        (good.len() - 1, "checksum"),
    ];
    for (len, section) in cases {
        match Solution::from_bytes(&good[..len]) {
            Err(SolutionError::Truncated {
                section: s, len: l, ..
            }) => {
                assert_eq!((s, l), (section, len as u64), "cut at {len}");
            }
            other => panic!("cut at {len}: expected truncation in the {section}, got {other:?}"),
        }
    }
    let e = Solution::from_bytes(&good[..nodes_at + 7])
        .unwrap_err()
        .to_string();
    assert!(e.contains("truncated in the node radiosity"), "{e}");
    let mut long = good.clone();
    long.push(0);
    assert!(matches!(
        Solution::from_bytes(&long),
        Err(SolutionError::Trailing { .. })
    ));
}

#[test]
fn huge_counts_are_refused_before_allocating() {
    let good = sample();
    // Offsets in the header: polygons 32, nodes 40, pending 48, shots 56.
    for (at, value, what) in [
        (32, u64::MAX, "polygon count"),
        (40, u64::MAX, "node count"),
        (48, u64::MAX, "pending node count"),
        (56, u64::MAX, "shot count"),
        (56, MAX_SHOTS + 1, "shot count"),
    ] {
        let mut b = good.clone();
        put_u64(&mut b, at, value);
        match Solution::from_bytes(&b) {
            Err(SolutionError::Count { what: w, count, .. }) => {
                assert_eq!((w, count), (what, value));
            }
            other => panic!("{what} = {value}: {other:?}"),
        }
    }
    // Within the limits but far beyond the file: truncation, found from the counts alone.
    let mut b = good.clone();
    put_u64(&mut b, 40, MAX_NODES as u64);
    match Solution::from_bytes(&b) {
        Err(SolutionError::Truncated {
            section, needed, ..
        }) => {
            assert_eq!(section, "node radiosity");
            assert!(needed > (MAX_NODES * NODE_BYTES) as u64);
        }
        other => panic!("{other:?}"),
    }
    let mut b = good.clone();
    put_u64(&mut b, 56, MAX_SHOTS);
    assert!(matches!(
        Solution::from_bytes(&b),
        Err(SolutionError::Truncated {
            section: "shot history",
            ..
        })
    ));
    // The chosen shots' count (a u32 at 12): beyond its limit, and within it past the file.
    for (value, refused) in [(u32::MAX, true), (MAX_CHOSEN as u32 + 1, true), (9, false)] {
        let mut b = good.clone();
        b[12..16].copy_from_slice(&value.to_le_bytes());
        match Solution::from_bytes(&b) {
            Err(SolutionError::Count { what, count, .. }) if refused => {
                assert_eq!((what, count), ("chosen shot count", u64::from(value)));
            }
            Err(SolutionError::Trailing { .. } | SolutionError::Truncated { .. }) if !refused => {}
            other => panic!("chosen = {value}: {other:?}"),
        }
    }
}

#[test]
fn corrupt_bytes_fail_the_checksum_and_the_counts_check_each_other() {
    let good = sample();
    let mut b = good.clone();
    let mid = HEADER_BYTES + SETTINGS_BYTES + STATE_BYTES + 4 * POLYGON_BYTES + 100;
    b[mid] ^= 0x10;
    assert!(matches!(
        Solution::from_bytes(&b),
        Err(SolutionError::Checksum { .. })
    ));
    // A writer that gets the counts wrong but the checksum right is caught by the table.
    let mut b = good.clone();
    let n = u64::from_le_bytes(b[40..48].try_into().unwrap());
    let p = u64::from_le_bytes(b[48..56].try_into().unwrap());
    put_u64(&mut b, 40, n - 1);
    put_u64(&mut b, 48, p + 2);
    let body = b.len() - 8;
    let sum = fnv1a(&b[..body]);
    put_u64(&mut b, body, sum);
    match Solution::from_bytes(&b) {
        Err(SolutionError::Invalid { what }) => assert!(what.contains("polygon table"), "{what}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn another_scene_is_named_by_its_first_differing_polygon() {
    let scene = scene();
    let sol = solved(&scene, &settings(&scene), 3);
    assert!(sol.check_scene(&scene).is_ok());
    assert!(sol.restore_hierarchy(&scene).is_ok());

    let mut moved = scene.clone();
    moved.polygons[2].corners[1].z += 1e-12;
    let e = sol.check_scene(&moved).unwrap_err();
    assert_eq!(
        e,
        SolutionError::Scene {
            what: "polygon 2 (object wall): its geometry differs".into()
        }
    );
    assert!(e.to_string().starts_with("made for another scene"), "{e}");

    let mut repainted = scene.clone();
    repainted.polygons[1].reflectance[2] = 0.7;
    assert_eq!(
        sol.check_scene(&repainted).unwrap_err(),
        SolutionError::Scene {
            what: "polygon 1 (object floor): its material differs".into()
        }
    );
    let mut unstitched = scene.clone();
    unstitched.polygons[3].stitches.clear();
    assert!(sol
        .check_scene(&unstitched)
        .unwrap_err()
        .to_string()
        .contains("polygon 3"));

    let mut fewer = scene.clone();
    fewer.polygons.pop();
    match sol.restore_hierarchy(&fewer) {
        Err(SolutionError::Scene { what }) => {
            assert!(what.contains("3 polygons as cut, the solution 4"), "{what}")
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
    // Another patch size makes other hierarchies: refused when restoring into a solver.
    let mut finer = settings(&scene);
    finer.hierarchy.patch_size = 0.1;
    let mut other = solver(&scene, &finer);
    assert!(matches!(
        sol.restore_into(&mut other),
        Err(SolutionError::Scene { .. })
    ));
}
