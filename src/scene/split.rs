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

use super::{bilinear, edge_parameter, Cut, Polygon, Scene};
use glam::DVec3;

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

/// A parent's edge that a cut divided: its end points and the cut points strictly inside it.
struct CutEdge {
    a: DVec3,
    b: DVec3,
    points: Vec<DVec3>,
}

/// The two parent edges the cut crosses, with the pieces' own corners on them (the same f64
/// values the pieces hold, so the stitched neighbour's vertices are bit-identical).
fn cut_edges_of(parent: &Polygon, parts: &[Polygon], along_u: bool) -> [CutEdge; 2] {
    let c = &parent.corners;
    let inner = &parts[1..];
    if along_u {
        [
            CutEdge {
                a: c[0],
                b: c[1],
                points: inner.iter().map(|q| q.corners[0]).collect(),
            },
            CutEdge {
                a: c[3],
                b: c[2],
                points: inner.iter().map(|q| q.corners[3]).collect(),
            },
        ]
    } else {
        [
            CutEdge {
                a: c[0],
                b: c[3],
                points: inner.iter().map(|q| q.corners[0]).collect(),
            },
            CutEdge {
                a: c[1],
                b: c[2],
                points: inner.iter().map(|q| q.corners[1]).collect(),
            },
        ]
    }
}

/// Adds to every polygon the cut points that lie strictly inside one of its edges, within
/// `1e-9` of the scene's size: the T-junctions the cut left (an uncut floor beside a cut wall,
/// or two parents cut into different numbers of pieces along a shared edge). Candidate pairs
/// come from a uniform grid over the cut edges' bounding boxes.
fn stitch(polygons: &mut [Polygon], cut_edges: &[CutEdge], size: f64) {
    if cut_edges.is_empty() {
        return;
    }
    let tol = 1e-9 * size.max(f64::MIN_POSITIVE);
    let grid = EdgeGrid::new(cut_edges, tol);
    let mut candidates = Vec::new();
    for q in polygons.iter_mut() {
        let n = usize::from(q.sides);
        let mut found: Vec<DVec3> = Vec::new();
        for k in 0..n {
            let (a, b) = (q.corners[k], q.corners[(k + 1) % n]);
            let len = (b - a).length();
            if len <= tol {
                continue;
            }
            let inside = tol / len;
            grid.near(a.min(b) - tol, a.max(b) + tol, &mut candidates);
            for &i in &candidates {
                let f = &cut_edges[i];
                let collinear = edge_parameter(a, b, f.a, tol).is_some()
                    && edge_parameter(a, b, f.b, tol).is_some();
                if !collinear {
                    continue;
                }
                for &p in &f.points {
                    let strictly_inside = edge_parameter(a, b, p, tol)
                        .is_some_and(|t| t > inside && t < 1.0 - inside);
                    if strictly_inside && !found.contains(&p) {
                        found.push(p);
                    }
                }
            }
        }
        q.stitches = found;
    }
}

/// A uniform 32^3 grid over the cut edges' bounding boxes (expanded by `tol`).
struct EdgeGrid {
    lo: DVec3,
    extent: DVec3,
    cells: Vec<Vec<u32>>,
}

impl EdgeGrid {
    const N: usize = 32;

    fn new(cut_edges: &[CutEdge], tol: f64) -> EdgeGrid {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for e in cut_edges {
            lo = lo.min(e.a.min(e.b));
            hi = hi.max(e.a.max(e.b));
        }
        lo -= DVec3::splat(tol);
        hi += DVec3::splat(tol);
        let mut grid = EdgeGrid {
            lo,
            extent: (hi - lo).max(DVec3::splat(tol)),
            cells: vec![Vec::new(); Self::N.pow(3)],
        };
        for (i, e) in cut_edges.iter().enumerate() {
            for c in grid.cells_of(e.a.min(e.b) - tol, e.a.max(e.b) + tol) {
                grid.cells[c].push(i as u32);
            }
        }
        grid
    }

    /// The cells a box `[lo, hi]` touches.
    fn cells_of(&self, lo: DVec3, hi: DVec3) -> impl Iterator<Item = usize> {
        let n = Self::N;
        let cell = |p: DVec3| {
            let q = ((p - self.lo) / self.extent * n as f64).floor();
            [q.x, q.y, q.z].map(|v| (v.max(0.0) as usize).min(n - 1))
        };
        let (c0, c1) = (cell(lo), cell(hi));
        (c0[0]..=c1[0]).flat_map(move |x| {
            (c0[1]..=c1[1]).flat_map(move |y| (c0[2]..=c1[2]).map(move |z| (x * n + y) * n + z))
        })
    }

    /// The edges whose cells a box `[lo, hi]` touches, each once, into `out`.
    fn near(&self, lo: DVec3, hi: DVec3, out: &mut Vec<usize>) {
        out.clear();
        for c in self.cells_of(lo, hi) {
            out.extend(self.cells[c].iter().map(|&i| i as usize));
        }
        out.sort_unstable();
        out.dedup();
    }
}

impl Scene {
    /// This scene with every quad of aspect above `max_aspect` cut into near-square pieces (see
    /// [`pieces`]); pieces replace their parent in place, so polygon order is kept. `0`
    /// returns the scene unchanged. [`Scene::source_polygons`] keeps the count before cutting,
    /// [`Scene::split_polygons`] counts the polygons cut.
    pub fn split_elongated(&self, max_aspect: f64, min_length: f64) -> Scene {
        let mut polygons = Vec::with_capacity(self.polygons.len());
        let mut cut_edges = Vec::new();
        let mut cuts = Vec::new();
        // Where each old polygon's pieces start, and whether it was cut now.
        let mut moved = Vec::with_capacity(self.polygons.len());
        for p in &self.polygons {
            match pieces(p, max_aspect, min_length) {
                (1, _) => {
                    moved.push((polygons.len(), false));
                    polygons.push(p.clone());
                }
                (k, along_u) => {
                    moved.push((polygons.len(), true));
                    cuts.push(Cut {
                        first: polygons.len(),
                        count: k,
                        along_u,
                        parent: p.clone(),
                    });
                    let parts = cut(p, k, along_u);
                    cut_edges.extend(cut_edges_of(p, &parts, along_u));
                    polygons.extend(parts);
                }
            }
        }
        let cut_now = cuts.len();
        // An earlier cut keeps its meaning if none of its pieces was cut again.
        for c in &self.cuts {
            let range = moved.get(c.first..c.first + c.count);
            if let Some(range) = range.filter(|r| r.iter().all(|&(_, again)| !again)) {
                cuts.push(Cut {
                    first: range[0].0,
                    ..c.clone()
                });
            }
        }
        cuts.sort_by_key(|c| c.first);
        stitch(&mut polygons, &cut_edges, self.diagonal());
        Scene {
            polygons,
            split_polygons: self.split_polygons + cut_now,
            cuts,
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

    /// A 5 x 1 emitting wall standing on the edge y = 0 of a 5 x 5 floor, cut along `v`.
    fn wall_on_floor_edge() -> Polygon {
        Polygon::new(
            &[
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::new(0.0, 0.0, 1.0),
                DVec3::new(5.0, 0.0, 1.0),
                DVec3::new(5.0, 0.0, 0.0),
            ],
            [0.5; 3],
            [1.0; 3],
            1,
        )
    }

    #[test]
    fn an_uncut_neighbour_is_stitched_at_the_cut_points() {
        // A 5 x 5 floor and a 5 x 1 wall standing on its edge y = 0: the wall is cut into 5,
        // its cut points (1..4, 0, 0) lie inside the floor's first edge.
        let floor = rect(5.0, 5.0);
        let wall = wall_on_floor_edge();
        let scene =
            Scene::from_polygons("t", vec![floor.clone(), wall], vec!["f".into(), "w".into()]);
        let split = scene.split_elongated(2.0, 0.0);
        assert_eq!(split.polygons.len(), 6);
        let f = &split.polygons[0];
        let mut xs: Vec<f64> = f.stitches.iter().map(|p| p.x).collect();
        xs.sort_by(f64::total_cmp);
        assert_eq!(xs, [1.0, 2.0, 3.0, 4.0]);
        assert!(f.stitches.iter().all(|p| p.y == 0.0 && p.z == 0.0));
        // The pieces' own corners, bit for bit: the rasteriser gets identical vertices.
        for p in &f.stitches {
            assert!(split.polygons[1..].iter().any(|w| w.corners.contains(p)));
        }
        assert!(split.polygons[1..].iter().all(|w| w.stitches.is_empty()));
        // Outline: corner 0, the four stitches in order, then corners 1, 2, 3.
        let o = f.outline();
        assert_eq!(o.len(), 8);
        assert_eq!(o[0], floor.corners[0]);
        assert_eq!(o[5], floor.corners[1]);
        assert!(o[1..5].windows(2).all(|w| w[0].x < w[1].x));
        // The fan covers the floor once, counter-clockwise.
        let tris = f.triangles();
        assert_eq!((tris.len(), f.triangle_count()), (8, 8));
        let mut area = 0.0;
        for t in &tris {
            let n = (t[1] - t[0]).cross(t[2] - t[0]);
            assert!(n.dot(f.normal) > 0.0, "a triangle faces away");
            area += 0.5 * n.length();
        }
        assert!((area / f.area - 1.0).abs() < 1e-12, "{area} vs {}", f.area);
        // Without stitches the two-triangle split is kept.
        assert_eq!((floor.triangles().len(), floor.triangle_count()), (2, 2));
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

    /// The floor-and-wall scene of the stitching test, with a 1 x 10 strip (cut along `v`)
    /// after it.
    fn floor_wall_strip() -> Scene {
        let floor = rect(5.0, 5.0);
        let wall = wall_on_floor_edge();
        let mut strip = rect(1.0, 10.0);
        for c in &mut strip.corners {
            c.z = 2.0;
        }
        Scene::from_polygons(
            "t",
            vec![floor, wall, strip],
            vec!["f".into(), "w".into(), "s".into()],
        )
    }

    #[test]
    fn draw_units_draw_each_cut_polygon_whole_and_cover_every_polygon_once() {
        let scene = floor_wall_strip();
        let split = scene.split_elongated(2.0, 0.0);
        assert_eq!(split.polygons.len(), 1 + 5 + 10);
        assert_eq!(split.cuts.len(), 2);
        let units = split.draw_units();
        let spans: Vec<(usize, usize, bool)> = units
            .iter()
            .map(|u| (u.first, u.count, u.along_u))
            .collect();
        assert_eq!(spans, [(0, 1, true), (1, 5, false), (6, 10, false)]);
        // The outlines are the loaded polygons: the floor without the stitches the wall's cut
        // left in it, the wall and the strip whole.
        assert!(!split.polygons[0].stitches.is_empty());
        for (u, loaded) in units.iter().zip(&scene.polygons) {
            assert_eq!(u.outline.corners, loaded.corners);
            assert!(u.outline.stitches.is_empty());
            assert_eq!(u.outline.triangles().len(), 2);
        }
        // Piece i of a unit is the strip [i / count, (i + 1) / count] of its parameter square.
        for u in &units[1..] {
            for i in 0..u.count {
                let piece = &split.polygons[u.first + i];
                let t = |j: usize| j as f64 / u.count as f64;
                let at = |a: f64, b: f64| {
                    if u.along_u {
                        u.outline.point(a, b)
                    } else {
                        u.outline.point(b, a)
                    }
                };
                let want = if u.along_u {
                    [
                        at(t(i), 0.0),
                        at(t(i + 1), 0.0),
                        at(t(i + 1), 1.0),
                        at(t(i), 1.0),
                    ]
                } else {
                    [
                        at(t(i), 0.0),
                        at(t(i), 1.0),
                        at(t(i + 1), 1.0),
                        at(t(i + 1), 0.0),
                    ]
                };
                for (c, w) in piece.corners.iter().zip(want) {
                    assert!((*c - w).length() < 1e-12, "{c} vs {w}");
                }
            }
        }
    }

    #[test]
    fn a_second_split_keeps_the_first_cuts_and_a_stale_cut_draws_every_piece_as_it_is() {
        let scene = floor_wall_strip();
        let once = scene.split_elongated(6.0, 0.0);
        // Only the strip (aspect 10) is cut at 6; the wall (5) is cut the second time.
        assert_eq!(once.cuts.iter().map(|c| c.first).collect::<Vec<_>>(), [2]);
        let twice = once.split_elongated(2.0, 0.0);
        let spans: Vec<(usize, usize)> = twice.cuts.iter().map(|c| (c.first, c.count)).collect();
        assert_eq!(spans, [(1, 5), (6, 10)]);
        assert_eq!(twice.draw_units().len(), 3);
        // Moved after the cut (the parent no longer matches its pieces), or its cuts
        // dropped: each polygon drawn by itself, the floor with its stitches.
        let mut moved = twice.clone();
        for p in &mut moved.polygons[6..] {
            for c in &mut p.corners {
                c.z += 1.0;
            }
        }
        let mut dropped = twice.clone();
        dropped.cuts.clear();
        for edited in [moved, dropped] {
            let units = edited.draw_units();
            assert_eq!(units.len(), edited.polygons.len());
            for (i, u) in units.iter().enumerate() {
                assert_eq!((u.first, u.count), (i, 1));
                assert_eq!(u.outline, edited.polygons[i]);
            }
        }
    }
}
