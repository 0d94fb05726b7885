//! The scene: planar convex polygons with Lambertian reflectance and emitted radiosity, grouped
//! into named objects, plus an optional camera. Loaded from OBJ + MTL (`obj.rs`); every polygon
//! that leaves this module is validated: finite, planar, convex, non-degenerate, with
//! reflectance in [0, 1) and non-negative emission per RGB channel.

mod obj;
pub mod split;

use crate::error::Result;
use glam::DVec3;
use std::path::Path;

/// RGB triple, one value per channel.
pub type Rgb = [f64; 3];

/// One planar convex polygon (a triangle or a quad).
///
/// The parameter square `(u, v) in [0,1]^2` maps bilinearly onto the corners:
/// `P(0,0) = corners[0]`, `P(1,0) = corners[1]`, `P(1,1) = corners[2]`, `P(0,1) = corners[3]`.
/// A triangle repeats its last corner (`corners[3] == corners[2]`), so the map collapses the
/// edge `v = 1` onto that corner. Corners run counter-clockwise seen from the front, which is
/// the side `normal` points to.
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    pub corners: [DVec3; 4],
    /// 3 or 4.
    pub sides: u8,
    pub normal: DVec3,
    pub area: f64,
    pub reflectance: Rgb,
    /// Emitted radiosity, W/m^2 per channel.
    pub emission: Rgb,
    /// Index into [`Scene::objects`].
    pub object: usize,
    /// Corners of neighbouring pieces that lie inside this polygon's edges (T-junctions left by
    /// [`Scene::split_elongated`]); the rasterised outline includes them, so the pieces and
    /// this polygon meet without cracks. Empty for polygons as loaded.
    pub stitches: Vec<DVec3>,
}

impl Polygon {
    /// A polygon from 3 or 4 counter-clockwise corners. Normal and area come from the corners
    /// (Newell's method); the caller has validated planarity and convexity.
    pub fn new(corners: &[DVec3], reflectance: Rgb, emission: Rgb, object: usize) -> Polygon {
        assert!(
            corners.len() == 3 || corners.len() == 4,
            "polygon of {} corners",
            corners.len()
        );
        let c = [
            corners[0],
            corners[1],
            corners[2],
            *corners.get(3).unwrap_or(&corners[2]),
        ];
        let newell = newell_normal(corners);
        Polygon {
            corners: c,
            sides: corners.len() as u8,
            normal: newell.normalize(),
            area: 0.5 * newell.length(),
            reflectance,
            emission,
            object,
            stitches: Vec::new(),
        }
    }

    /// The boundary as rasterised: the corners counter-clockwise, with the stitches inserted
    /// in order along the edges they lie on.
    pub fn outline(&self) -> Vec<DVec3> {
        self.outline_points().into_iter().map(|o| o.point).collect()
    }

    /// [`Polygon::outline`] with each point's edge and place along it.
    pub fn outline_points(&self) -> Vec<OutlinePoint> {
        let n = usize::from(self.sides);
        let mut out = Vec::with_capacity(n + self.stitches.len());
        for k in 0..n {
            let (a, b) = (self.corners[k], self.corners[(k + 1) % n]);
            out.push(OutlinePoint {
                point: a,
                edge: k,
                t: 0.0,
            });
            let tol = 1e-6 * (b - a).length();
            let mut on: Vec<OutlinePoint> = self
                .stitches
                .iter()
                .filter_map(|&p| {
                    edge_parameter(a, b, p, tol)
                        .filter(|&t| t > 0.0 && t < 1.0)
                        .map(|t| OutlinePoint {
                            point: p,
                            edge: k,
                            t,
                        })
                })
                .collect();
            on.sort_by(|x, y| x.t.total_cmp(&y.t));
            out.extend(on);
        }
        out
    }

    /// The triangles the rasteriser draws: two (a quad) or one (a triangle), or with stitches a
    /// fan from the centre over [`Polygon::outline`].
    pub fn triangles(&self) -> Vec<[DVec3; 3]> {
        let c = self.corners;
        if self.stitches.is_empty() {
            return if self.sides == 3 {
                vec![[c[0], c[1], c[2]]]
            } else {
                vec![[c[0], c[1], c[2]], [c[0], c[2], c[3]]]
            };
        }
        let outline = self.outline();
        let m = self.centre();
        (0..outline.len())
            .map(|i| [m, outline[i], outline[(i + 1) % outline.len()]])
            .collect()
    }

    /// `triangles().len()` without building them.
    pub fn triangle_count(&self) -> usize {
        if self.stitches.is_empty() {
            usize::from(self.sides) - 2
        } else {
            usize::from(self.sides) + self.stitches.len()
        }
    }

    /// The bilinear map of the parameter square onto the polygon.
    pub fn point(&self, u: f64, v: f64) -> DVec3 {
        bilinear(&self.corners, u, v)
    }

    /// The polygon's centre, `P(0.5, 0.5)`.
    pub fn centre(&self) -> DVec3 {
        self.point(0.5, 0.5)
    }

    /// True when the polygon emits in any channel.
    pub fn is_emitter(&self) -> bool {
        self.emission.iter().any(|&e| e > 0.0)
    }

    /// True when the polygon reflects in any channel.
    pub fn is_reflector(&self) -> bool {
        self.reflectance.iter().any(|&r| r > 0.0)
    }
}

/// A point of a polygon's outline: corner `edge` when `t` is 0, else the stitch a fraction
/// `t` in `(0, 1)` of the way along the edge from corner `edge` to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlinePoint {
    pub point: DVec3,
    pub edge: usize,
    pub t: f64,
}

/// Where `p` lies along the line through `a` and `b` (`0` at `a`, `1` at `b`), when it is
/// within `tol` of that line; `None` otherwise, and for a degenerate segment (NaN fails both).
pub fn edge_parameter(a: DVec3, b: DVec3, p: DVec3, tol: f64) -> Option<f64> {
    let e = b - a;
    let t = (p - a).dot(e) / e.length_squared();
    ((p - a - t * e).length_squared() <= tol * tol).then_some(t)
}

/// `P(u, v)` for four corners in the order of [`Polygon::corners`].
pub fn bilinear(c: &[DVec3; 4], u: f64, v: f64) -> DVec3 {
    (1.0 - v) * ((1.0 - u) * c[0] + u * c[1]) + v * ((1.0 - u) * c[3] + u * c[2])
}

/// Newell's normal: twice the vector area of a closed polygon.
pub fn newell_normal(corners: &[DVec3]) -> DVec3 {
    let mut n = DVec3::ZERO;
    for (i, a) in corners.iter().enumerate() {
        let b = corners[(i + 1) % corners.len()];
        n += a.cross(b);
    }
    n
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub eye: DVec3,
    pub target: DVec3,
    pub up: DVec3,
    /// Vertical field of view in degrees.
    pub fov_y_deg: f64,
}

/// A loaded, validated scene.
/// What a warning is about: a stable identifier for scripts and reports (the message is prose
/// and may be reworded).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WarningKind {
    /// A statement the loader does not know, ignored.
    UnknownStatement,
    /// A slightly non-planar face, projected onto its best-fit plane.
    NonPlanarFace,
    /// Corners on a straight edge, dropped.
    StraightCorner,
    /// A non-convex quad, split into two triangles.
    NonConvexQuad,
    /// Coplanar, same-facing faces that overlap.
    CoplanarOverlap,
    /// Faces back to back in one plane (a two-sided sheet), moved apart.
    BackToBack,
    /// Shots were taken but no light reached any reflecting surface (faces wound the wrong way).
    NoLightReached,
    /// The safety cap on shots stopped the solve before its error tolerance.
    Unconverged,
}

/// A non-fatal finding: its kind and one line of text (with `file:line` where there is one).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Warning {
    pub kind: WarningKind,
    pub message: String,
}

impl Warning {
    pub fn new(kind: WarningKind, message: impl Into<String>) -> Warning {
        Warning {
            kind,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

#[derive(Clone, Debug)]
pub struct Scene {
    /// File stem, for reports.
    pub name: String,
    pub polygons: Vec<Polygon>,
    /// Object (OBJ `o`/`g`) names; `Polygon::object` indexes this.
    pub objects: Vec<String>,
    /// From the `.camera` file beside the OBJ, when there is one.
    pub camera: Option<Camera>,
    /// Non-fatal findings (repaired faces, coplanar overlaps), one line each.
    pub warnings: Vec<Warning>,
    /// Polygons as loaded or built, before [`Scene::split_elongated`].
    pub source_polygons: usize,
    /// How many of those [`Scene::split_elongated`] cut into pieces.
    pub split_polygons: usize,
    /// The polygons [`Scene::split_elongated`] cut, in polygon order: where their pieces are
    /// and the whole polygon as loaded, which the hemicube draws as one ([`Scene::draw_units`]).
    pub cuts: Vec<Cut>,
}

/// One polygon cut into pieces: `polygons[first..first + count]`, strips across `u` (or `v`)
/// in parameter order, and the polygon as it was before the cut.
#[derive(Clone, Debug, PartialEq)]
pub struct Cut {
    pub first: usize,
    pub count: usize,
    pub along_u: bool,
    pub parent: Polygon,
}

impl Cut {
    /// Whether `pieces` still tile the parent: the first and the last piece have the parent's
    /// corners at its ends of the cut, within `tol`.
    fn fits(&self, pieces: &[Polygon], tol: f64) -> bool {
        let (Some(a), Some(b)) = (pieces.first(), pieces.last()) else {
            return false;
        };
        let c = &self.parent.corners;
        let near = |p: DVec3, q: DVec3| (p - q).length() <= tol;
        // Along u the first piece holds corners 0 and 3, the last 1 and 2; along v the first
        // holds 0 and 1, the last 2 and 3.
        let (ends_a, ends_b) = if self.along_u {
            ([0, 3], [1, 2])
        } else {
            ([0, 1], [2, 3])
        };
        ends_a.iter().all(|&k| near(a.corners[k], c[k]))
            && ends_b.iter().all(|&k| near(b.corners[k], c[k]))
    }
}

/// What the hemicube draws as one outline: polygons `first..first + count` of the scene, which
/// tile `outline`'s parameter square in `count` equal strips along `u` (`along_u`) or `v`.
/// An uncut polygon is its own unit (`count` 1) with its outline as loaded (no stitches: the
/// T-junctions they close exist only between pieces, which a unit draws as one).
#[derive(Clone, Debug, PartialEq)]
pub struct DrawUnit {
    pub first: usize,
    pub count: usize,
    pub along_u: bool,
    pub outline: Polygon,
}

impl Scene {
    /// Loads and validates an OBJ file, its MTL libraries and an optional `STEM.camera` file.
    pub fn load(path: &Path) -> Result<Scene> {
        obj::load(path)
    }

    /// A scene built in code (tests, generators). Runs no file validation.
    pub fn from_polygons(name: &str, polygons: Vec<Polygon>, objects: Vec<String>) -> Scene {
        Scene {
            name: name.to_string(),
            source_polygons: polygons.len(),
            split_polygons: 0,
            polygons,
            objects,
            camera: None,
            warnings: Vec::new(),
            cuts: Vec::new(),
        }
    }

    /// Per polygon, the index in `units` ([`Scene::draw_units`]) of the unit that draws it.
    pub fn unit_of_polygons(&self, units: &[DrawUnit]) -> Vec<u32> {
        let mut unit_of = vec![0u32; self.polygons.len()];
        for (i, u) in units.iter().enumerate() {
            unit_of[u.first..u.first + u.count].fill(i as u32);
        }
        unit_of
    }

    /// The units the hemicube draws, covering every polygon once in order: each cut polygon
    /// whole (its pieces take their IDs from where a pixel falls along the cut), every other
    /// polygon by itself, without the stitches that closed the T-junctions with pieces (a
    /// whole cut has none: the outlines are the loaded mesh). If a cut's pieces no longer lie
    /// where it says (a scene edited after the cut, or its cuts dropped), every polygon is
    /// drawn by itself as it is, stitches included.
    pub fn draw_units(&self) -> Vec<DrawUnit> {
        let n = self.polygons.len();
        let tol = 1e-9 * self.diagonal();
        let mut end = 0;
        let valid = !self.cuts.is_empty()
            && self.cuts.iter().all(|c| {
                let ok = c.count >= 1 && c.first >= end && c.first + c.count <= n;
                end = c.first + c.count;
                ok && c.fits(&self.polygons[c.first..end], tol)
            });
        let single = |i: usize| DrawUnit {
            first: i,
            count: 1,
            along_u: true,
            outline: if valid {
                Polygon {
                    stitches: Vec::new(),
                    ..self.polygons[i].clone()
                }
            } else {
                self.polygons[i].clone()
            },
        };
        if !valid {
            return (0..n).map(single).collect();
        }
        let mut units = Vec::with_capacity(n);
        let mut next = 0;
        for c in &self.cuts {
            units.extend((next..c.first).map(single));
            units.push(DrawUnit {
                first: c.first,
                count: c.count,
                along_u: c.along_u,
                outline: Polygon {
                    stitches: Vec::new(),
                    ..c.parent.clone()
                },
            });
            next = c.first + c.count;
        }
        units.extend((next..n).map(single));
        units
    }

    /// Objects to report: the named ones, or more where a polygon (built in code) names a
    /// higher index.
    pub fn object_count(&self) -> usize {
        self.polygons
            .iter()
            .map(|p| p.object + 1)
            .max()
            .unwrap_or(0)
            .max(self.objects.len())
    }

    /// Axis-aligned bounds `(min, max)` of all corners.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        bounds_of(&self.polygons)
    }

    /// Length of the bounds' diagonal: the scene's size scale.
    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = self.bounds();
        (hi - lo).length()
    }

    /// Total emitted power per channel, `sum A E`.
    pub fn emitted_power(&self) -> Rgb {
        let mut p = [0.0; 3];
        for poly in &self.polygons {
            for (k, pk) in p.iter_mut().enumerate() {
                *pk += poly.area * poly.emission[k];
            }
        }
        p
    }
}

/// Pairs `(i, j)`, `i < j`, of polygons that lie in one plane, face the same way and overlap
/// with positive area (sharing an edge or a corner is not overlapping). Such pairs are legal
/// but ambiguous: which of the two a hemicube pixel shows is the rasteriser's (deterministic)
/// choice. Polygons are bucketed by plane, so the cost is near-linear for real scenes.
pub fn coplanar_overlaps(polygons: &[Polygon]) -> Vec<(usize, usize)> {
    coplanar_pairs(polygons, true)
}

/// Pairs `(i, j)`, `i < j`, of polygons that lie in one plane back to back, facing opposite
/// ways, and overlap with positive area: a two-sided sheet written as two faces. Each one's
/// back face is as near as the other's front, so a hemicube pixel would show either
/// ([`separate_back_to_back`] moves them apart).
pub fn back_to_back(polygons: &[Polygon]) -> Vec<(usize, usize)> {
    coplanar_pairs(polygons, false)
}

/// [`coplanar_overlaps`] (`same_facing`) or [`back_to_back`].
fn coplanar_pairs(polygons: &[Polygon], same_facing: bool) -> Vec<(usize, usize)> {
    use std::collections::HashMap;
    let size = diagonal_of(polygons).max(f64::MIN_POSITIVE);
    // Planes closer than this count as one; a coarse key, then an exact check.
    let plane_tol = 1e-7 * size;
    // The plane's key up to its orientation (back-to-back faces share it): the normal turned
    // to have its largest component positive.
    let key = |p: &Polygon| {
        let n = p.normal;
        let largest = if n.x.abs() >= n.y.abs() && n.x.abs() >= n.z.abs() {
            n.x
        } else if n.y.abs() >= n.z.abs() {
            n.y
        } else {
            n.z
        };
        let n = if largest < 0.0 { -n } else { n };
        let d = n.dot(p.corners[0]);
        (
            (n.x * 1e5).round() as i64,
            (n.y * 1e5).round() as i64,
            (n.z * 1e5).round() as i64,
            (d / (1e3 * plane_tol)).round() as i64,
        )
    };
    let mut buckets: HashMap<(i64, i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in polygons.iter().enumerate() {
        buckets.entry(key(p)).or_default().push(i);
    }
    let mut out = Vec::new();
    for members in buckets.values() {
        for (a, &i) in members.iter().enumerate() {
            for &j in &members[a + 1..] {
                let (p, q) = (&polygons[i], &polygons[j]);
                let facing = p.normal.dot(q.normal);
                let oriented = if same_facing {
                    facing > 1.0 - 1e-9
                } else {
                    facing < -1.0 + 1e-9
                };
                let coplanar = oriented
                    && q.corners
                        .iter()
                        .all(|c| p.normal.dot(*c - p.corners[0]).abs() <= plane_tol);
                if coplanar && overlap_2d(p, q, 1e-9 * size) {
                    out.push((i.min(j), i.max(j)));
                }
            }
        }
    }
    out.sort_unstable();
    out
}

/// The bounds of `polygons`' corners.
fn bounds_of(polygons: &[Polygon]) -> (DVec3, DVec3) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for c in polygons.iter().flat_map(|p| &p.corners) {
        lo = lo.min(*c);
        hi = hi.max(*c);
    }
    (lo, hi)
}

/// The diagonal of the bounds of `polygons`' corners.
fn diagonal_of(polygons: &[Polygon]) -> f64 {
    let (lo, hi) = bounds_of(polygons);
    (hi - lo).length()
}

/// How far [`separate_back_to_back`] moves each face of a back-to-back pair along its normal,
/// as a fraction of the scene's diagonal: far above the depth buffer's resolution (reversed-Z
/// `f32`, about `6e-8` of the distance) and the vertices' `f32` positions (about `6e-8` of the
/// scene's size), far below anything a scene models (1 mm across a room of 10 m is `1e-4`).
pub const BACK_TO_BACK_OFFSET: f64 = 1e-5;

/// Moves each polygon of a [`back_to_back`] pair by [`BACK_TO_BACK_OFFSET`] of the scene's
/// diagonal along its own normal, so the two faces of a two-sided sheet stand apart, each in
/// front on its own side. Returns the pairs found (indices into `polygons`).
pub fn separate_back_to_back(polygons: &mut [Polygon]) -> Vec<(usize, usize)> {
    let pairs = back_to_back(polygons);
    if pairs.is_empty() {
        return pairs;
    }
    let offset = BACK_TO_BACK_OFFSET * diagonal_of(polygons);
    let mut moved = vec![false; polygons.len()];
    for &(i, j) in &pairs {
        for k in [i, j] {
            if std::mem::replace(&mut moved[k], true) {
                continue;
            }
            let p = &polygons[k];
            let corners: Vec<DVec3> = p.corners[..p.sides as usize]
                .iter()
                .map(|&c| c + offset * p.normal)
                .collect();
            polygons[k] = Polygon::new(&corners, p.reflectance, p.emission, p.object);
        }
    }
    pairs
}

/// Separating-axis test in the plane of `p` (both convex, coplanar): true when the two overlap
/// by more than `eps` along every edge normal.
fn overlap_2d(p: &Polygon, q: &Polygon, eps: f64) -> bool {
    let n = p.normal;
    let e1 = n.any_orthonormal_vector();
    let e2 = n.cross(e1);
    let flat = |poly: &Polygon| -> Vec<(f64, f64)> {
        poly.corners[..poly.sides as usize]
            .iter()
            .map(|c| (c.dot(e1), c.dot(e2)))
            .collect()
    };
    let (a, b) = (flat(p), flat(q));
    for poly in [&a, &b] {
        for k in 0..poly.len() {
            let (x0, y0) = poly[k];
            let (x1, y1) = poly[(k + 1) % poly.len()];
            let (ax, ay) = (y1 - y0, x0 - x1);
            let len = (ax * ax + ay * ay).sqrt();
            if len == 0.0 {
                continue;
            }
            let range = |pts: &[(f64, f64)]| {
                pts.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(x, y)| {
                        let t = (x * ax + y * ay) / len;
                        (lo.min(t), hi.max(t))
                    })
            };
            let (alo, ahi) = range(&a);
            let (blo, bhi) = range(&b);
            if ahi.min(bhi) - alo.max(blo) <= eps {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square_normal_area_and_map() {
        let c = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(2.0, 1.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        ];
        let p = Polygon::new(&c, [0.5; 3], [0.0; 3], 0);
        assert_eq!(p.normal, DVec3::Z);
        assert!((p.area - 2.0).abs() < 1e-15);
        assert_eq!(p.point(0.5, 0.5), DVec3::new(1.0, 0.5, 0.0));
        assert_eq!(p.point(1.0, 1.0), c[2]);
    }

    fn square(x0: f64, y0: f64, s: f64) -> Polygon {
        let c = [
            DVec3::new(x0, y0, 0.0),
            DVec3::new(x0 + s, y0, 0.0),
            DVec3::new(x0 + s, y0 + s, 0.0),
            DVec3::new(x0, y0 + s, 0.0),
        ];
        Polygon::new(&c, [0.5; 3], [0.0; 3], 0)
    }

    #[test]
    fn coplanar_overlaps_are_found_and_touching_neighbours_are_not() {
        let mut flipped = square(0.2, 0.2, 0.5);
        flipped.corners.reverse();
        flipped.normal = -flipped.normal;
        let polys = vec![
            square(0.0, 0.0, 1.0),
            square(1.0, 0.0, 1.0), // shares an edge with 0
            square(0.5, 0.5, 1.0), // overlaps 0 and 1
            square(3.0, 3.0, 1.0), // apart
            flipped,               // inside 0 but facing the other way
        ];
        assert_eq!(coplanar_overlaps(&polys), vec![(0, 2), (1, 2)]);
    }

    #[test]
    fn back_to_back_faces_are_found_and_moved_apart_each_along_its_normal() {
        let mut flipped = square(0.2, 0.2, 0.5);
        flipped.corners.reverse();
        flipped.normal = -flipped.normal;
        let mut polys = vec![
            square(0.0, 0.0, 1.0),
            square(0.5, 0.5, 1.0), // overlaps 0, facing the same way
            square(3.0, 3.0, 1.0), // apart
            flipped.clone(),       // inside 0 and 1, facing the other way
        ];
        assert_eq!(back_to_back(&polys), vec![(0, 3), (1, 3)]);
        assert_eq!(coplanar_overlaps(&polys), vec![(0, 1)]);
        let before = polys.clone();
        assert_eq!(separate_back_to_back(&mut polys), vec![(0, 3), (1, 3)]);
        let (lo, hi) = (DVec3::ZERO, DVec3::new(4.0, 4.0, 0.0));
        let offset = BACK_TO_BACK_OFFSET * (hi - lo).length();
        for k in [0, 1, 3] {
            let (a, b) = (&before[k], &polys[k]);
            assert_eq!(a.normal, b.normal);
            assert!((a.area - b.area).abs() < 1e-12);
            for (c, d) in a.corners.iter().zip(&b.corners) {
                assert!(
                    (*d - *c - offset * a.normal).length() < 1e-12,
                    "{k}: {c} -> {d}"
                );
            }
        }
        assert_eq!(polys[2].corners, before[2].corners);
        // Apart, they are no longer back to back.
        assert!(back_to_back(&polys).is_empty());
    }

    #[test]
    fn triangle_collapses_last_edge() {
        let c = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let p = Polygon::new(&c, [0.5; 3], [0.0; 3], 0);
        assert_eq!(p.sides, 3);
        assert!((p.area - 0.5).abs() < 1e-15);
        assert_eq!(p.point(0.3, 1.0), DVec3::Y);
    }
}
