//! The renderer's reconstruction on the CPU, in f64: the parameter of a surface point and the
//! radiance the camera pass shows there (`src/render.rs`'s module doc), for the tests that check
//! images and exported meshes against the solution.

use glam::DVec3;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::scene::{Polygon, Scene};
use std::f64::consts::PI;

/// `(u, v)` of a point in a polygon's plane, by Newton's method on the bilinear map.
pub fn inverse_bilinear(poly: &Polygon, p: DVec3) -> (f64, f64) {
    let c = &poly.corners;
    let e1 = (c[1] - c[0]).normalize();
    let e2 = poly.normal.cross(e1);
    let flat = |q: DVec3| (q.dot(e1), q.dot(e2));
    let (mut u, mut v) = (0.5, 0.5);
    for _ in 0..50 {
        let r = poly.point(u, v) - p;
        let pu = (1.0 - v) * (c[1] - c[0]) + v * (c[2] - c[3]);
        let pv = (1.0 - u) * (c[3] - c[0]) + u * (c[2] - c[1]);
        let ((a, b), (cc, d), (r0, r1)) = (flat(pu), flat(pv), flat(r));
        let det = a * d - b * cc;
        u -= (d * r0 - cc * r1) / det;
        v -= (a * r1 - b * r0) / det;
    }
    (u, v)
}

/// Radiance `(B + rho a) / pi` at `(u, v)` of polygon `p` as the module doc defines it:
/// bilinear between the centres of its leaves, constant within half a leaf of its edge; with
/// `flat`, the value of the leaf that contains the point.
pub fn expected(
    scene: &Scene,
    h: &Hierarchy,
    p: usize,
    u: f64,
    v: f64,
    flat: bool,
    ambient: Option<[f64; 3]>,
) -> [f64; 3] {
    let d = h.depth(p);
    let n = 1u32 << d;
    let leaf = |i: u32, j: u32| h.radiosity(p, NodeId::new(d, i, j));
    let b = if flat {
        let idx = |t: f64| ((t * f64::from(n)).floor() as u32).min(n - 1);
        leaf(idx(u), idx(v))
    } else {
        // Leaf i's centre is at (i + 0.5) / n; clamp to the first and last centres.
        let coord = |t: f64| {
            let s = (t * f64::from(n) - 0.5).clamp(0.0, f64::from(n - 1));
            let i0 = (s.floor() as u32).min(n.saturating_sub(2));
            (i0, (i0 + 1).min(n - 1), s - f64::from(i0))
        };
        let ((i0, i1, fu), (j0, j1, fv)) = (coord(u), coord(v));
        let (b00, b10, b01, b11) = (leaf(i0, j0), leaf(i1, j0), leaf(i0, j1), leaf(i1, j1));
        std::array::from_fn(|k| {
            (1.0 - fv) * ((1.0 - fu) * b00[k] + fu * b10[k])
                + fv * ((1.0 - fu) * b01[k] + fu * b11[k])
        })
    };
    let rho = scene.polygons[p].reflectance;
    let a = ambient.unwrap_or([0.0; 3]);
    std::array::from_fn(|k| (b[k] + rho[k] * a[k]) / PI)
}
