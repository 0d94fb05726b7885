//! A bounding-volume hierarchy over the scene's polygons, for the reference's visibility rays.
//!
//! Every polygon enters as one triangle (3 sides) or two (a quad split along `c0-c2`), tagged
//! with its polygon index. Intersection is Möller-Trumbore in `f64`, two-sided (a polygon's back
//! blocks light as well as its front), edges inclusive so the two halves of a quad leave no
//! crack on their shared diagonal. The tree is a median split on the centroids' widest axis:
//! the scenes are small enough that a better build would not pay for itself.

use crate::scene::Polygon;
use glam::DVec3;

/// Triangles per leaf, at most.
const LEAF_SIZE: usize = 4;
/// Traversal stack depth; a median split keeps the depth at about `log2(triangles)`.
const STACK: usize = 64;

#[derive(Clone, Copy, Debug)]
struct Triangle {
    v0: DVec3,
    e1: DVec3,
    e2: DVec3,
    /// `e1 x e2`: the plane's normal, unnormalised.
    normal: DVec3,
    /// `|e1| |e2|`, for the relative parallel-ray threshold.
    scale: f64,
    polygon: u32,
}

impl Triangle {
    fn new(a: DVec3, b: DVec3, c: DVec3, polygon: u32) -> Triangle {
        let (e1, e2) = (b - a, c - a);
        Triangle {
            v0: a,
            e1,
            e2,
            normal: e1.cross(e2),
            scale: e1.length() * e2.length(),
            polygon,
        }
    }

    fn vertices(&self) -> [DVec3; 3] {
        [self.v0, self.v0 + self.e1, self.v0 + self.e2]
    }

    fn bounds(&self) -> (DVec3, DVec3) {
        let [a, b, c] = self.vertices();
        (a.min(b).min(c), a.max(b).max(c))
    }

    /// The ray parameter of the hit of `o + t d`, if any (any `t`; the caller bounds it).
    /// `d_len` is `|d|`.
    #[inline]
    fn intersect(&self, o: DVec3, d: DVec3, d_len: f64) -> Option<f64> {
        let p = d.cross(self.e2);
        let det = self.e1.dot(p);
        // Parallel (or degenerate): a ray in the triangle's plane does not count as blocked.
        if det.abs() <= 1e-14 * d_len * self.scale {
            return None;
        }
        let inv = 1.0 / det;
        let s = o - self.v0;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(self.e1);
        let v = d.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        Some(self.e2.dot(q) * inv)
    }
}

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    /// Leaf: first triangle; inner: left child (the right child is `first + 1`).
    first: u32,
    /// Triangles in a leaf; 0 marks an inner node.
    count: u32,
}

/// The hierarchy. Immutable after [`Bvh::new`]; shared by the worker threads.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    triangles: Vec<Triangle>,
}

/// A ray `o + t d`, with `1/d` precomputed for the slab test.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: DVec3,
    pub dir: DVec3,
    inv_dir: DVec3,
    len: f64,
}

impl Ray {
    pub fn new(origin: DVec3, dir: DVec3) -> Ray {
        Ray {
            origin,
            dir,
            inv_dir: DVec3::ONE / dir,
            len: dir.length(),
        }
    }

    /// The parameter interval in which the ray is inside the box, clipped to `[t0, t1]`.
    #[inline]
    fn hits_box(&self, lo: DVec3, hi: DVec3, t0: f64, t1: f64) -> bool {
        let a = (lo - self.origin) * self.inv_dir;
        let b = (hi - self.origin) * self.inv_dir;
        // f64::min/max drop a NaN operand (0 * inf when the origin lies on a slab), which keeps
        // such a ray inside the slab: conservative.
        let near = a.min(b);
        let far = a.max(b);
        let t_near = near.x.max(near.y).max(near.z).max(t0);
        let t_far = far.x.min(far.y).min(far.z).min(t1);
        t_near <= t_far
    }
}

impl Bvh {
    /// Builds the hierarchy over all polygons of a scene.
    pub fn new(polygons: &[Polygon]) -> Bvh {
        let mut triangles = Vec::with_capacity(2 * polygons.len());
        for (i, p) in polygons.iter().enumerate() {
            let c = &p.corners;
            triangles.push(Triangle::new(c[0], c[1], c[2], i as u32));
            if p.sides == 4 {
                triangles.push(Triangle::new(c[0], c[2], c[3], i as u32));
            }
        }
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * triangles.len() / LEAF_SIZE + 1),
            triangles,
        };
        if !bvh.triangles.is_empty() {
            bvh.nodes.push(Node {
                lo: DVec3::ZERO,
                hi: DVec3::ZERO,
                first: 0,
                count: 0,
            });
            let n = bvh.triangles.len();
            bvh.build(0, 0, n);
        }
        bvh
    }

    fn build(&mut self, node: usize, start: usize, end: usize) {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let (mut clo, mut chi) = (lo, hi);
        for t in &self.triangles[start..end] {
            let (a, b) = t.bounds();
            lo = lo.min(a);
            hi = hi.max(b);
            let c = 0.5 * (a + b);
            clo = clo.min(c);
            chi = chi.max(c);
        }
        self.nodes[node].lo = lo;
        self.nodes[node].hi = hi;
        let extent = chi - clo;
        if end - start <= LEAF_SIZE || extent.max_element() <= 0.0 {
            self.nodes[node].first = start as u32;
            self.nodes[node].count = (end - start) as u32;
            return;
        }
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        let key = |t: &Triangle| {
            let (a, b) = t.bounds();
            (a + b)[axis]
        };
        let mid = (start + end) / 2;
        self.triangles[start..end]
            .select_nth_unstable_by(mid - start, |p, q| key(p).total_cmp(&key(q)));
        let left = self.nodes.len();
        let blank = Node {
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            first: 0,
            count: 0,
        };
        self.nodes.push(blank);
        self.nodes.push(blank);
        self.nodes[node].first = left as u32;
        self.nodes[node].count = 0;
        self.build(left, start, mid);
        self.build(left + 1, mid, end);
    }

    /// Calls `leaf` with the first index and the triangles of every leaf whose box passes
    /// `visit`, until `leaf` returns true; returns whether it did.
    #[inline]
    fn walk(
        &self,
        visit: impl Fn(&Node) -> bool,
        mut leaf: impl FnMut(usize, &[Triangle]) -> bool,
    ) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let mut stack = [0u32; STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if !visit(node) {
                continue;
            }
            if node.count > 0 {
                let s = node.first as usize;
                if leaf(s, &self.triangles[s..s + node.count as usize]) {
                    return true;
                }
            } else {
                debug_assert!(top + 2 <= STACK, "BVH deeper than its traversal stack");
                stack[top] = node.first;
                stack[top + 1] = node.first + 1;
                top += 2;
            }
        }
        false
    }

    /// True when the ray hits a triangle of a polygon other than `skip` with `t0 < t < t1`.
    pub fn occluded(&self, ray: &Ray, t0: f64, t1: f64, skip: [u32; 2]) -> bool {
        self.walk(
            |n| ray.hits_box(n.lo, n.hi, t0, t1),
            |_, tris| {
                tris.iter().any(|t| {
                    t.polygon != skip[0]
                        && t.polygon != skip[1]
                        && matches!(t.intersect(ray.origin, ray.dir, ray.len), Some(h) if h > t0 && h < t1)
                })
            },
        )
    }

    /// The nearest hit `(t, polygon)` with `t0 < t < t1`.
    #[cfg(test)]
    pub fn closest(&self, ray: &Ray, t0: f64, t1: f64) -> Option<(f64, u32)> {
        self.closest_except(ray, t0, t1, u32::MAX)
    }

    /// The nearest hit `(t, polygon)` with `t0 < t < t1` on a polygon other than `skip`.
    pub fn closest_except(&self, ray: &Ray, t0: f64, t1: f64, skip: u32) -> Option<(f64, u32)> {
        let best = std::cell::Cell::new(t1);
        let mut hit = None;
        self.walk(
            |n| ray.hits_box(n.lo, n.hi, t0, best.get()),
            |_, tris| {
                for t in tris.iter().filter(|t| t.polygon != skip) {
                    if let Some(h) = t.intersect(ray.origin, ray.dir, ray.len) {
                        if h > t0 && h < best.get() {
                            best.set(h);
                            hit = Some((h, t.polygon));
                        }
                    }
                }
                false
            },
        );
        hit
    }

    /// The triangles of polygons other than `skip` that may cross a segment between two points
    /// of the convex hull of `hull`, appended to `out`: their box overlaps the hull's box and
    /// their plane has hull points strictly (beyond `slack`, a length absorbing rounding) on
    /// both sides. Every other triangle provably misses every such segment, so rays between
    /// the hull's points need only be tested against these.
    pub fn hull_candidates(&self, hull: &[DVec3], slack: f64, skip: [u32; 2], out: &mut Vec<u32>) {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for &p in hull {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let overlaps = |a: DVec3, b: DVec3| a.cmplt(hi).all() && b.cmpgt(lo).all();
        self.walk(
            |n| overlaps(n.lo, n.hi),
            |first, tris| {
                for (k, t) in tris.iter().enumerate() {
                    if t.polygon == skip[0] || t.polygon == skip[1] {
                        continue;
                    }
                    let (a, b) = t.bounds();
                    if !overlaps(a, b) {
                        continue;
                    }
                    let len = t.normal.length();
                    if len == 0.0 {
                        continue;
                    }
                    let (mut above, mut below) = (false, false);
                    for &p in hull {
                        let d = t.normal.dot(p - t.v0) / len;
                        above |= d > slack;
                        below |= d < -slack;
                    }
                    if above && below {
                        out.push((first + k) as u32);
                    }
                }
                false
            },
        );
    }

    /// [`Bvh::hull_candidates`] is not empty.
    #[cfg(test)]
    pub fn may_block_hull(&self, hull: &[DVec3], slack: f64, skip: [u32; 2]) -> bool {
        let mut out = Vec::new();
        self.hull_candidates(hull, slack, skip, &mut out);
        !out.is_empty()
    }

    /// True when the ray hits one of the triangles `candidates` (from
    /// [`Bvh::hull_candidates`]) with `t0 < t < t1`.
    #[inline]
    pub fn occluded_among(&self, ray: &Ray, t0: f64, t1: f64, candidates: &[u32]) -> bool {
        candidates.iter().any(|&i| {
            matches!(self.triangles[i as usize].intersect(ray.origin, ray.dir, ray.len), Some(h) if h > t0 && h < t1)
        })
    }
}
