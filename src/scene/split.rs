//! Splitting elongated quads into near-square pieces, so that the quadtree over each piece's
//! parameter square has near-square nodes.
//!
//! A quadtree halves the parameter square in both directions, so an `L x 1` quad gets `L:1`
//! nodes at every level, and the isotropic mip LOD of the shared ID texture links them by their
//! long side: along a contact edge the row of nodes is decided at centres far from the edge
//! (docs/stability.md, finding 4). Cutting the quad into `round(L)` strips across its long
//! direction gives pieces of aspect `L / round(L)` (within `[0.89, 1.13]` above the default
//! threshold 4), each its own polygon with its own hierarchy; the object stays the same, so
//! per-object results keep their meaning. Shared edges between pieces are exact; an uncut
//! neighbour meets the cut points as T-junctions (a crack of at most f32 rounding).

use super::{bilinear, Polygon, Scene};

/// Most pieces one polygon is cut into.
pub const MAX_PIECES: usize = 4096;

/// Into how many pieces, and along which parameter direction (`true`: `u`), a polygon is cut.
///
/// Only quads are cut: `aspect = lu / lv` from the mean lengths of the opposite parameter
/// edges (`lu` along `u`). Above `max_aspect` (`0` disables), the long direction is cut into
/// `round(aspect)` pieces, but never into pieces shorter than `min_length` along it (strips
/// narrower than a patch become pieces about a patch long, not squares), and at most
/// [`MAX_PIECES`]. A sheared parallelogram has aspect 1 by this measure: cutting it would only
/// make more slivers.
pub fn pieces(poly: &Polygon, max_aspect: f64, min_length: f64) -> (usize, bool) {
    if poly.sides != 4 || max_aspect <= 0.0 || !max_aspect.is_finite() {
        return (1, true);
    }
    let c = &poly.corners;
    let lu = 0.5 * ((c[1] - c[0]).length() + (c[2] - c[3]).length());
    let lv = 0.5 * ((c[3] - c[0]).length() + (c[2] - c[1]).length());
    let (long, short, along_u) = if lu >= lv {
        (lu, lv, true)
    } else {
        (lv, lu, false)
    };
    let aspect = long / short;
    // NaN (a degenerate quad) is not cut either.
    if aspect.is_nan() || aspect <= max_aspect {
        return (1, along_u);
    }
    let by_length = if min_length > 0.0 {
        (long / min_length).floor()
    } else {
        f64::INFINITY
    };
    let k = aspect.round().min(by_length).min(MAX_PIECES as f64);
    if k >= 2.0 {
        (k as usize, along_u)
    } else {
        (1, along_u)
    }
}

/// The `k` pieces of `poly` cut along `u` (or `v`) at `i / k`. Shared cut points are computed
/// by one formula for both neighbours, so the pieces meet without cracks; the plane (normal)
/// is the parent's, the corner order (counter-clockwise) too.
pub fn cut(poly: &Polygon, k: usize, along_u: bool) -> Vec<Polygon> {
    let c = &poly.corners;
    let at = |i: usize| if i == k { 1.0 } else { i as f64 / k as f64 };
    (0..k)
        .map(|i| {
            let (t0, t1) = (at(i), at(i + 1));
            let corners = if along_u {
                [
                    bilinear(c, t0, 0.0),
                    bilinear(c, t1, 0.0),
                    bilinear(c, t1, 1.0),
                    bilinear(c, t0, 1.0),
                ]
            } else {
                [
                    bilinear(c, 0.0, t0),
                    bilinear(c, 1.0, t0),
                    bilinear(c, 1.0, t1),
                    bilinear(c, 0.0, t1),
                ]
            };
            let mut piece = Polygon::new(&corners, poly.reflectance, poly.emission, poly.object);
            piece.normal = poly.normal;
            piece
        })
        .collect()
}

impl Scene {
    /// This scene with every quad of aspect above `max_aspect` cut into near-square pieces (see
    /// [`pieces`]); pieces replace their parent in place, so polygon order is kept. `0`
    /// returns the scene unchanged. [`Scene::source_polygons`] keeps the count before cutting,
    /// [`Scene::split_polygons`] counts the polygons cut.
    pub fn split_elongated(&self, max_aspect: f64, min_length: f64) -> Scene {
        let mut polygons = Vec::with_capacity(self.polygons.len());
        let mut cut_now = 0;
        for p in &self.polygons {
            match pieces(p, max_aspect, min_length) {
                (1, _) => polygons.push(p.clone()),
                (k, along_u) => {
                    cut_now += 1;
                    polygons.extend(cut(p, k, along_u));
                }
            }
        }
        Scene {
            polygons,
            split_polygons: self.split_polygons + cut_now,
            ..self.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn rect(l: f64, w: f64) -> Polygon {
        let c = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(l, 0.0, 0.0),
            DVec3::new(l, w, 0.0),
            DVec3::new(0.0, w, 0.0),
        ];
        Polygon::new(&c, [0.5; 3], [0.0; 3], 0)
    }

    #[test]
    fn long_quads_are_cut_into_near_square_pieces_that_tile_them() {
        for (l, w, want) in [
            (100.0, 1.0, 100),
            (1.0, 20.0, 20),
            (2.4, 1.0, 2),
            (1.9, 1.0, 1),
        ] {
            let p = rect(l, w);
            let (k, along_u) = pieces(&p, 2.0, 0.0);
            let k = if l / w > 2.0 || w / l > 2.0 { k } else { 1 };
            assert_eq!(k, want, "{l} x {w}");
            if k == 1 {
                continue;
            }
            assert_eq!(along_u, l > w);
            let parts = cut(&p, k, along_u);
            let area: f64 = parts.iter().map(|q| q.area).sum();
            assert!((area / p.area - 1.0).abs() < 1e-12, "{area} vs {}", p.area);
            for q in &parts {
                let (kq, _) = pieces(q, 2.0, 0.0);
                assert_eq!(kq, 1, "a piece is not cut again");
                assert_eq!(q.normal, p.normal);
                assert!((q.area * k as f64 / p.area - 1.0).abs() < 1e-12);
            }
            // Neighbours share their cut corners exactly: no cracks.
            for pair in parts.windows(2) {
                let (a, b) = (&pair[0].corners, &pair[1].corners);
                if along_u {
                    assert_eq!((a[1], a[2]), (b[0], b[3]));
                } else {
                    assert_eq!((a[3], a[2]), (b[0], b[1]));
                }
            }
            // The outer corners are the parent's, bit for bit.
            assert_eq!(parts[0].corners[0], p.corners[0]);
            assert_eq!(parts[k - 1].corners[2], p.corners[2]);
        }
    }

    #[test]
    fn strips_narrower_than_a_patch_become_pieces_a_patch_long() {
        // 1 x 0.01 at patch 0.16: floor(1 / 0.16) = 6 pieces, not 100.
        assert_eq!(pieces(&rect(1.0, 0.01), 2.0, 0.16), (6, true));
        // Shorter than two patches: not cut at all.
        assert_eq!(pieces(&rect(0.3, 0.01), 2.0, 0.16).0, 1);
        // The cap.
        assert_eq!(pieces(&rect(1e6, 1.0), 2.0, 0.0).0, MAX_PIECES);
        // Disabled, triangles and sheared parallelograms are left alone.
        assert_eq!(pieces(&rect(100.0, 1.0), 0.0, 0.0).0, 1);
        let tri = Polygon::new(
            &[
                DVec3::ZERO,
                DVec3::new(100.0, 0.0, 0.0),
                DVec3::new(0.0, 1.0, 0.0),
            ],
            [0.5; 3],
            [0.0; 3],
            0,
        );
        assert_eq!(pieces(&tri, 2.0, 0.0).0, 1);
        let s = 10f64.to_radians();
        let sheared = Polygon::new(
            &[
                DVec3::ZERO,
                DVec3::new(1.0, 0.0, 0.0),
                DVec3::new(1.0 + s.cos(), s.sin(), 0.0),
                DVec3::new(s.cos(), s.sin(), 0.0),
            ],
            [0.5; 3],
            [0.0; 3],
            0,
        );
        assert_eq!(pieces(&sheared, 2.0, 0.0).0, 1);
    }

    #[test]
    fn a_split_scene_keeps_objects_power_and_order() {
        let mut lamp = rect(1.0, 1.0);
        lamp.emission = [1.0; 3];
        let mut floor = rect(10.0, 1.0);
        floor.object = 1;
        let scene = Scene::from_polygons("s", vec![lamp, floor], vec!["lamp".into(), "f".into()]);
        let split = scene.split_elongated(2.0, 0.0);
        assert_eq!(split.polygons.len(), 11);
        assert_eq!(split.source_polygons, 2);
        assert_eq!(split.split_polygons, 1);
        assert_eq!(split.polygons[0], scene.polygons[0]);
        assert!(split.polygons[1..].iter().all(|p| p.object == 1));
        assert_eq!(split.emitted_power(), scene.emitted_power());
        assert_eq!(scene.split_elongated(0.0, 0.0).polygons.len(), 2);
    }
}
