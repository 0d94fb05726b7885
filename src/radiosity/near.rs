//! Near receivers: a shooter node whose centre lies within a few of its own sizes of another
//! polygon in front of it. The shot sees the scene from that centre, so visibility and the
//! node's radiosity, taken as uniform over the node, are worst where receivers are close
//! against the node's size: along contact lines (a block standing on a floor), in corners, under
//! furniture. Such a node is shot as its children instead (docs/method.md, section 1.7).
//!
//! Pure geometry: [`NearIndex`] keeps, per polygon, the other polygons that may come that close
//! (found once, when the hierarchy is built), and answers per node.

use super::node::NodeId;
use crate::scene::{bilinear, Polygon, Scene};
use glam::DVec3;

/// How much farther than `fraction` node sizes a polygon whose plane crosses the node still
/// makes it near. On the Cornell box the floor's front corner by the green wall, 1.4 of its
/// sizes from the short block's front face, whose plane crosses it, saw that face from its
/// centre edge-on: the face's end by it came out 3.1 points darker than its other end
/// (docs/results.md, "Debts paid back through the wrong transport, measured").
pub const STRADDLE_SIZES: f64 = 2.0;

/// A polygon's geometry, as the distance needs it.
#[derive(Clone, Debug)]
struct Outline {
    corners: [DVec3; 4],
    sides: usize,
    normal: DVec3,
}

/// Per polygon, the polygons that can be near one of its nodes.
#[derive(Clone, Debug, Default)]
pub struct NearIndex {
    outlines: Vec<Outline>,
    candidates: Vec<Vec<u32>>,
    /// Distance, in node sizes, under which a polygon is near.
    fraction: f64,
}

/// The distance from `x` to the planar convex polygon of `corners[..sides]` with unit normal
/// `normal`.
pub fn point_polygon_distance(x: DVec3, corners: &[DVec3], normal: DVec3) -> f64 {
    let n = corners.len();
    let h = (x - corners[0]).dot(normal);
    let foot = x - normal * h;
    // Inside when the foot is on the inner side of every edge (counter-clockwise about normal).
    let inside = (0..n).all(|i| {
        let (a, b) = (corners[i], corners[(i + 1) % n]);
        (b - a).cross(foot - a).dot(normal) >= 0.0
    });
    if inside {
        return h.abs();
    }
    (0..n)
        .map(|i| segment_distance(x, corners[i], corners[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

fn segment_distance(x: DVec3, a: DVec3, b: DVec3) -> f64 {
    let e = b - a;
    let len2 = e.length_squared();
    let t = if len2 > 0.0 {
        ((x - a).dot(e) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - (a + e * t)).length()
}

/// Boxes of polygon corners.
fn bounds(p: &Polygon) -> (DVec3, DVec3) {
    let c = &p.corners[..p.sides as usize];
    let lo = c.iter().fold(DVec3::splat(f64::INFINITY), |m, &v| m.min(v));
    let hi = c
        .iter()
        .fold(DVec3::splat(f64::NEG_INFINITY), |m, &v| m.max(v));
    (lo, hi)
}

/// True when both ends of some edge of `p` lie on `q`: the two meet along `p`'s own boundary
/// (walls meeting in a corner, a block's face standing on the floor). There the form factor is
/// analytic and nothing is hidden; a finer shot only sees the receivers at more grazing angles,
/// which links them coarser.
fn holds_an_edge_of(q: &Polygon, p: &Polygon, eps: f64) -> bool {
    let n = p.sides as usize;
    let on_q =
        |x: DVec3| point_polygon_distance(x, &q.corners[..q.sides as usize], q.normal) <= eps;
    (0..n).any(|i| on_q(p.corners[i]) && on_q(p.corners[(i + 1) % n]))
}

impl NearIndex {
    /// The index for `fraction` (0: nothing is ever near). Polygon `q` is a candidate of `p`
    /// when some corner of `q` lies in front of `p`'s plane and their boxes come within
    /// [`STRADDLE_SIZES`] times `fraction` times `p`'s size (no node of `p` is larger).
    /// O(polygons^2) box tests.
    pub fn new(scene: &Scene, fraction: f64) -> NearIndex {
        let outlines: Vec<Outline> = scene
            .polygons
            .iter()
            .map(|p| Outline {
                corners: p.corners,
                sides: p.sides as usize,
                normal: p.normal,
            })
            .collect();
        if fraction <= 0.0 {
            return NearIndex {
                candidates: vec![Vec::new(); outlines.len()],
                outlines,
                fraction,
            };
        }
        let boxes: Vec<(DVec3, DVec3)> = scene.polygons.iter().map(bounds).collect();
        let candidates = scene
            .polygons
            .iter()
            .enumerate()
            .map(|(p, poly)| {
                let reach = STRADDLE_SIZES * fraction * poly.area.sqrt();
                let (lo, hi) = (boxes[p].0 - reach, boxes[p].1 + reach);
                // In front beyond rounding: coplanar neighbours are not near.
                let eps = 1e-9 * (1.0 + poly.area.sqrt());
                (0..scene.polygons.len())
                    .filter(|&q| {
                        q != p
                            && boxes[q].0.cmple(hi).all()
                            && boxes[q].1.cmpge(lo).all()
                            && scene.polygons[q].corners[..scene.polygons[q].sides as usize]
                                .iter()
                                .any(|&c| (c - poly.corners[0]).dot(poly.normal) > eps)
                            && !holds_an_edge_of(&scene.polygons[q], poly, eps)
                    })
                    .map(|q| q as u32)
                    .collect()
            })
            .collect();
        NearIndex {
            outlines,
            candidates,
            fraction,
        }
    }

    /// True when another polygon in front of polygon `p` comes within `fraction * size` of the
    /// centre of `node` of `p` (size `size`), or within [`STRADDLE_SIZES`] times that with its
    /// plane crossing the node (corners on both sides).
    pub fn node_is_near(&self, p: usize, node: NodeId, size: f64) -> bool {
        if self.fraction <= 0.0 {
            return false;
        }
        let (u0, v0, u1, v1) = node.uv_rect();
        let outline = &self.outlines[p].corners;
        let centre = bilinear(outline, 0.5 * (u0 + u1), 0.5 * (v0 + v1));
        if self.is_near(p, centre, size) {
            return true;
        }
        // A polygon whose plane crosses the node: part of the node sees its front and part
        // does not, and the shot, from one point, sees it edge-on or not at all.
        let reach = STRADDLE_SIZES * self.fraction * size;
        let corners =
            [(u0, v0), (u1, v0), (u1, v1), (u0, v1)].map(|(u, v)| bilinear(outline, u, v));
        let eps = 1e-6 * size;
        self.candidates[p].iter().any(|&q| {
            let o = &self.outlines[q as usize];
            let h = corners.map(|c| (c - o.corners[0]).dot(o.normal));
            h.iter().any(|&x| x > eps)
                && h.iter().any(|&x| x < -eps)
                && point_polygon_distance(centre, &o.corners[..o.sides], o.normal) < reach
        })
    }

    /// True when another polygon in front of polygon `p` comes within `fraction * size` of
    /// `centre` (a node of `p` of size `size`).
    pub fn is_near(&self, p: usize, centre: DVec3, size: f64) -> bool {
        if self.fraction <= 0.0 {
            return false;
        }
        let reach = self.fraction * size;
        self.candidates[p].iter().any(|&q| {
            let o = &self.outlines[q as usize];
            point_polygon_distance(centre, &o.corners[..o.sides], o.normal) < reach
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z: f64, s: f64) -> [DVec3; 4] {
        [
            DVec3::new(0.0, 0.0, z),
            DVec3::new(s, 0.0, z),
            DVec3::new(s, s, z),
            DVec3::new(0.0, s, z),
        ]
    }

    #[test]
    fn distance_to_a_square_inside_along_an_edge_and_at_a_corner() {
        let c = square(0.0, 1.0);
        let d = |x: f64, y: f64, z: f64| point_polygon_distance(DVec3::new(x, y, z), &c, DVec3::Z);
        assert!((d(0.5, 0.5, 2.0) - 2.0).abs() < 1e-15);
        assert!((d(0.5, 0.5, -0.5) - 0.5).abs() < 1e-15);
        // Beyond the edge x = 1 by 3, height 4: 5.
        assert!((d(4.0, 0.5, 4.0) - 5.0).abs() < 1e-12);
        // Beyond the corner (1, 1) by (1, 2), height 2: 3.
        assert!((d(2.0, 3.0, 2.0) - 3.0).abs() < 1e-12);
        // A triangle: the foot beyond its hypotenuse.
        let t = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let h = point_polygon_distance(DVec3::new(1.0, 1.0, 0.0), &t, DVec3::Z);
        assert!((h - 0.5f64.sqrt()).abs() < 1e-12);
    }

    fn wall_at(x: f64) -> Polygon {
        Polygon::new(
            &[
                DVec3::new(x, 0.0, 0.0),
                DVec3::new(x, 0.0, 1.0),
                DVec3::new(x, 1.0, 1.0),
                DVec3::new(x, 1.0, 0.0),
            ],
            [0.5; 3],
            [0.0; 3],
            1,
        )
    }

    /// A floor node that a standing face's plane crosses, 1.1 of its sizes from the face: near
    /// (from its centre the face is seen edge-on), though beyond the plain rule's one size; a
    /// face 1.8 sizes away whose plane passes beside the node: not near (within the crossing
    /// rule's two sizes, beyond the plain rule's one); the crossing face 3.2 sizes away: not
    /// near.
    #[test]
    fn a_node_that_a_near_polygons_plane_crosses_is_near() {
        let rho = [0.5; 3];
        let floor = Polygon::new(&square(0.0, 4.0), rho, [0.0; 3], 0);
        // A unit face standing on the floor from (c, d) along (1, 1): its plane meets the
        // floor in the line y = x - (c - d).
        let face = |c: f64, d: f64| {
            Polygon::new(
                &[
                    DVec3::new(c, d, 0.0),
                    DVec3::new(c + 1.0, d + 1.0, 0.0),
                    DVec3::new(c + 1.0, d + 1.0, 1.0),
                    DVec3::new(c, d, 1.0),
                ],
                rho,
                [0.0; 3],
                1,
            )
        };
        // The node: level 2 of the 4 x 4 floor, (0, 0), the unit square at the origin.
        let node = NodeId::new(2, 0, 0);
        let near = |wall: Polygon| {
            let scene =
                Scene::from_polygons("t", vec![floor.clone(), wall], vec!["f".into(), "w".into()]);
            NearIndex::new(&scene, 1.0).node_is_near(0, node, 1.0)
        };
        // y = x - 0.5 crosses the node; the face's nearest point (1.5, 1) is 1.12 from the
        // node's centre (0.5, 0.5).
        assert!(near(face(1.5, 1.0)));
        // y = x + 1.2 passes above every corner; the face's nearest point (1, 2.2) is 1.77
        // away.
        assert!(!near(face(1.0, 2.2)));
        // y = x - 0.5 again, the face from (3, 2.5): 3.2 away.
        assert!(!near(face(3.0, 2.5)));
        // Off: nothing is near.
        let scene = Scene::from_polygons(
            "t",
            vec![floor.clone(), face(1.5, 1.0)],
            vec!["f".into(), "w".into()],
        );
        assert!(!NearIndex::new(&scene, 0.0).node_is_near(0, node, 1.0));
    }

    /// A unit floor with a wall standing on it at x = 0.9 (facing -x, a block's face) and a
    /// coplanar neighbour at x < 0: a node by the wall is near, one in the middle is not, and
    /// the coplanar neighbour never is.
    #[test]
    fn a_node_by_a_wall_is_near_and_one_in_the_middle_is_not() {
        let rho = [0.5; 3];
        let floor = Polygon::new(&square(0.0, 1.0), rho, [0.0; 3], 0);
        let wall = wall_at(0.9);
        assert!(wall.normal.x < 0.0, "the wall faces the floor");
        let next = Polygon::new(&square(0.0, 1.0).map(|c| c - DVec3::X), rho, [0.0; 3], 2);
        let scene = Scene::from_polygons(
            "t",
            vec![floor, wall, next],
            vec!["f".into(), "w".into(), "n".into()],
        );
        let index = NearIndex::new(&scene, 1.0);
        assert_eq!(index.candidates[0], vec![1]);
        // A node of size 0.25 centred 0.025 from the wall: near; 0.275 from it: not.
        assert!(index.is_near(0, DVec3::new(0.875, 0.5, 0.0), 0.25));
        assert!(!index.is_near(0, DVec3::new(0.625, 0.5, 0.0), 0.25));
        // By the coplanar neighbour (x = 0): not near.
        assert!(!index.is_near(0, DVec3::new(0.125, 0.5, 0.0), 0.25));
        // Off: nothing is near.
        assert!(!NearIndex::new(&scene, 0.0).is_near(0, DVec3::new(0.99, 0.5, 0.0), 0.25));
        // The wall holds none of the floor's edges, but the floor holds the wall's bottom edge:
        // the floor is no candidate of the wall.
        assert!(
            !index.candidates[1].contains(&0),
            "{:?}",
            index.candidates[1]
        );
    }

    /// Polygons meeting along an edge of the shooter's polygon (a corner of a room) are not
    /// near: a wall standing on the floor's edge x = 1 is no candidate of the floor.
    #[test]
    fn a_wall_on_the_floor_s_edge_is_not_near() {
        let floor = Polygon::new(&square(0.0, 1.0), [0.5; 3], [0.0; 3], 0);
        let scene =
            Scene::from_polygons("t", vec![floor, wall_at(1.0)], vec!["f".into(), "w".into()]);
        let index = NearIndex::new(&scene, 1.0);
        assert!(index.candidates[0].is_empty());
        assert!(!index.is_near(0, DVec3::new(0.99, 0.5, 0.0), 0.25));
    }
}
