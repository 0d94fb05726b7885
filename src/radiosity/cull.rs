//! What a shot can leave out ([`Culling`]), decided on the CPU from geometry alone, before the
//! draw:
//! - polygons wholly behind the shooter's plane (the shooter itself and anything coplanar
//!   included) cannot be seen;
//! - polygons whose back faces the shooter are NOT left out: they write "nothing" but occlude.
//!   Culling them assumed closed solids, and a shooter can sit inside one: a coarse link
//!   pushes energy down to the leaves of a floor under a block too, and their shots then
//!   passed through the block (the Cornell box's objects 0.2-0.9 points brighter against the
//!   reference; drawing them cost nothing measurable in the room and the hall);
//! - each hemicube face draws only the polygons that can reach its frustum, and a face that
//!   none reaches needs no draw;
//! - when every remaining polygon lies in front of every other's plane, nothing can occlude
//!   anything from the shooter (a convex room seen from inside), so the shot skips the
//!   partial-occlusion pass (tried for up to [`NO_OCCLUDER_PROOF_MAX`] kept polygons: the
//!   proof is quadratic).

pub use crate::radiosity::hemicube::Culling;
use crate::radiosity::hemicube::{frame, Shot};
use crate::scene::Scene;

/// Most polygons a shot may keep for the no-occluder proof to be attempted.
pub const NO_OCCLUDER_PROOF_MAX: usize = 512;

impl Culling {
    /// The leave-out decisions for `shot`; `eps` is the distance below which a point counts as
    /// on a plane (the hemicube's clip offset).
    pub fn for_shot(scene: &Scene, shot: &Shot, eps: f64) -> Culling {
        let c = shot.centre;
        let n = shot.normal;
        // Every face's (right, up, forward) axes are the shooter's frame (t, b, n) up to order
        // and sign (`face_frustum`), so each corner's three frame coordinates are taken once
        // and each face reads its own from them (a negated dot product is the dot product
        // negated, bit for bit).
        let (t, b, _) = frame(shot);
        let mut polygons = Vec::new();
        let mut distance_sq = vec![f32::INFINITY; scene.polygons.len()];
        let mut face_polygons: [Vec<u32>; 5] = Default::default();
        for (i, p) in scene.polygons.iter().enumerate() {
            // Heights above the shooter's plane first: most polygons of a large scene lie
            // behind it, and need no more.
            let z = p.corners.map(|q| (q - c).dot(n));
            if !z.iter().any(|&z| z > eps) {
                continue;
            }
            let frame = std::array::from_fn::<_, 4, _>(|k| {
                let d = p.corners[k] - c;
                (d.dot(t), d.dot(b), z[k])
            });
            polygons.push(i as u32);
            distance_sq[i] = (p.centre() - c).length_squared() as f32;
            // Per face, the polygon unless it lies wholly outside one of its frustum's planes.
            for (face, list) in face_polygons.iter_mut().enumerate() {
                let coords = frame.map(|(x, y, z)| match face {
                    0 => (x, -y, z),
                    1 => (y, z, x),
                    2 => (-x, z, y),
                    3 => (-y, z, -x),
                    _ => (x, z, -y),
                });
                let all =
                    |test: fn(f64, f64, f64) -> bool| coords.iter().all(|&(x, y, w)| test(x, y, w));
                let outside = all(|x, _, w| x > w)
                    || all(|x, _, w| x < -w)
                    || all(|_, y, w| y > w)
                    || if face == 0 {
                        all(|_, y, w| y < -w)
                    } else {
                        all(|_, y, _| y < 0.0)
                    };
                if !outside {
                    list.push(i as u32);
                }
            }
        }
        // The proof is quadratic in the polygons kept, so it is only tried for up to
        // NO_OCCLUDER_PROOF_MAX of them (a few ms per shot); larger shots run the pass.
        let no_occluder = polygons.len() <= NO_OCCLUDER_PROOF_MAX
            && polygons.iter().all(|&a| {
                let pa = &scene.polygons[a as usize];
                polygons.iter().all(|&b| {
                    a == b
                        || scene.polygons[b as usize]
                            .corners
                            .iter()
                            .all(|&q| pa.normal.dot(q - pa.corners[0]) >= -eps)
                })
            });
        Culling {
            culled: scene.polygons.len() - polygons.len(),
            polygons,
            face_polygons,
            no_occluder,
            distance_sq,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radiosity::node::NodeId;
    use crate::scene::Polygon;
    use glam::DVec3;

    fn quad(c: [[f64; 3]; 4]) -> Polygon {
        let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
        Polygon::new(&c, [0.5; 3], [0.0; 3], 0)
    }

    fn unit_box() -> Scene {
        let f = [
            [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
            [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
            [[0., 0., 0.], [0., 0., 1.], [1., 0., 1.], [1., 0., 0.]],
            [[0., 1., 0.], [1., 1., 0.], [1., 1., 1.], [0., 1., 1.]],
            [[0., 0., 0.], [0., 1., 0.], [0., 1., 1.], [0., 0., 1.]],
            [[1., 0., 0.], [1., 0., 1.], [1., 1., 1.], [1., 1., 0.]],
        ];
        Scene::from_polygons(
            "box",
            f.iter().map(|c| quad(*c)).collect(),
            vec!["box".into()],
        )
    }

    fn shot_from(scene: &Scene, i: usize) -> Shot {
        let p = &scene.polygons[i];
        Shot {
            polygon: i,
            node: NodeId::ROOT,
            corners: p.corners,
            centre: p.centre(),
            normal: p.normal,
            tangent: p.corners[1] - p.corners[0],
            res: 64,
            area: p.area,
        }
    }

    #[test]
    fn a_convex_box_culls_only_the_shooter_and_has_no_occluder() {
        let scene = unit_box();
        let c = Culling::for_shot(&scene, &shot_from(&scene, 0), 1e-9);
        assert_eq!(c.polygons, vec![1, 2, 3, 4, 5]);
        assert_eq!(c.culled, 1);
        assert!(c.no_occluder);
        assert_eq!(c.faces(), [true; 5]);
        // From the floor's centre the ceiling lies above 45 degrees on every side: only the
        // top face draws it. Every wall reaches the top face and its own side face.
        assert!(c.face_polygons[0].contains(&1));
        for side in 1..5 {
            assert!(!c.face_polygons[side].contains(&1), "side face {side}");
        }
        assert_eq!(c.face_polygons[0], vec![1, 2, 3, 4, 5]);
        for wall in 2..6u32 {
            let sides = (1..5)
                .filter(|&f| c.face_polygons[f].contains(&wall))
                .count();
            assert!(sides >= 1, "wall {wall} in no side face");
        }
    }

    #[test]
    fn a_square_inside_is_an_occluder_from_either_side() {
        let mut scene = unit_box();
        // A small upward-facing square floating inside; its back faces the ceiling.
        scene.polygons.push(quad([
            [0.4, 0.4, 0.5],
            [0.6, 0.4, 0.5],
            [0.6, 0.6, 0.5],
            [0.4, 0.6, 0.5],
        ]));
        // Its back faces the floor: drawn all the same (it shadows the floor's shots too).
        let from_floor = Culling::for_shot(&scene, &shot_from(&scene, 0), 1e-9);
        assert!(from_floor.polygons.contains(&6));
        assert!(!from_floor.no_occluder, "the square shadows the ceiling");
        let from_ceiling = Culling::for_shot(&scene, &shot_from(&scene, 1), 1e-9);
        assert!(from_ceiling.polygons.contains(&6));
        assert!(!from_ceiling.no_occluder, "the square shadows the floor");
    }

    #[test]
    fn faces_that_see_nothing_are_skipped() {
        // Only a receiver straight above the shooter: the side faces see nothing.
        let scene = Scene::from_polygons(
            "two",
            vec![
                quad([[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]]),
                quad([
                    [0.4, 0.4, 2.],
                    [0.4, 0.6, 2.],
                    [0.6, 0.6, 2.],
                    [0.6, 0.4, 2.],
                ]),
            ],
            vec!["a".into()],
        );
        let c = Culling::for_shot(&scene, &shot_from(&scene, 0), 1e-9);
        assert_eq!(c.faces(), [true, false, false, false, false]);
    }
}
