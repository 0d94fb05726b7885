//! Near links take the shooter's unshot radiosity where it lies, not as its node's mean.
//!
//! A shot sends its node's mean unshot radiosity `u_s` and values each link at the analytic
//! factor to the whole node, `u_s * F(x -> node)`: right when `u_s` is uniform, or when the
//! receiver is far enough that every part of the node counts by its area. A receiver close to
//! a node whose radiosity varies across it sees the near parts weighted far above their area.
//! The case that matters: a floor node straddling the foot of a block, half of it dark under
//! the block. The block's lowest row sees only the lit half (the rest lies behind its tangent
//! plane), but the uniform value dilutes it by the dark half: those rows came out 13 % dark
//! on the Cornell box.
//!
//! With the node's parts `d` (its descendants a few levels down, area `a_d`, unshot `u_d`), a
//! receiver at `x` takes, per channel, the weight
//!
//! ```text
//! w(x) = sum_d u_d F(x -> d) / (u_s * sum_d F(x -> d))
//! ```
//!
//! times what the uniform shot gives it: the exact transfer from the parts, with the node's
//! visibility. That sum is taken for receivers within [`NEAR_SIZES`] of the node's size. A
//! farther receiver takes its first-order term. With `F(x -> d) ~ F(x -> c_a) (1 + g . (p_d -
//! c_a))` for parts small against the distance (`c_a` the parts' area centroid, `p_d` a part's
//! centre, `g` the gradient of `ln F` in the point shot from), the sum is
//!
//! ```text
//! w(x) = 1 + g . (c_u - c_a),   clamped to [min_d u_d, max_d u_d] / u_s
//! ```
//!
//! with `c_u` the centroid of the parts' unshot power: exact where the factor is linear in the
//! point shot from, and the clamp holds it to what a mean of the parts' ratios can be. Where
//! the term moves `w` by more than [`FAR_LINEAR`], or the receiver's tangent plane cuts the
//! node, the parts' sum is taken at any distance. Far is not uniform: a node whose radiosity
//! falls by a third across it, seen from two or three of its sizes, tilts what it sends by a
//! few percent, and the Cornell box's tall block's top, shot from four nodes of 8 cm, put
//! 2.7 % too much on the ceiling's corner above its dim side and 2 % too little on the far
//! side (the ceiling's bright ring along the walls). The solver then scales every link of
//! the shot so that it delivers what it did before: the shot's power and its closure stay
//! exact. Pure geometry on the `f64` form factor; the solver applies it (docs/method.md,
//! section 1.7).

use super::formfactor::{differential_area, point_to_polygon};
use super::hierarchy::Hierarchy;
use super::node::NodeId;
use crate::scene::{bilinear, Polygon, Rgb};
use glam::DVec3;

/// Levels below the shooter node the parts are taken at (64 parts), or the polygon's leaves.
pub const PART_LEVELS: u8 = 3;

/// Receivers whose centre lies within this many of the node's diagonals of its centre are
/// weighted; farther ones have a weight within a few percent of 1.
pub const NEAR_SIZES: f64 = 2.0;

/// A channel is weighted only when some part's unshot radiosity differs from the node's mean
/// by more than this fraction of it: every weight then lies within it of 1, below what the
/// weighting is for (a straddling node's parts differ by their whole value).
pub const UNIFORM: f64 = 0.05;

/// The largest first-order weight's distance from 1 taken as it is; beyond, the receiver
/// takes the parts' sum. The term left out is of the order of this one's square (a part's
/// factor falls as `1 / r^4` along the node's plane): 0.5-1 % at 0.1. Near the end of the
/// near zone a node half dark is far from linear: at two diagonals a shooter node of the
/// floor put the foot of a block's face 30-50 % dark (the white box at shooter size 0.015)
/// when every far receiver took the first-order term.
pub const FAR_LINEAR: f64 = 0.1;

/// Distance, in part diagonals, beyond which a part's factor is taken as a differential
/// area's.
pub const FAR_DIAGONALS: f64 = 2.0;

/// Distance, in part diagonals, beyond which (and within [`FAR_DIAGONALS`]) a part's factor is
/// the sum of its four quarters' differential-area factors: each quarter then lies at least
/// about twice its own diagonal away, where one differential area is as close as a whole
/// part is at [`FAR_DIAGONALS`]. Nearer, the exact polygon factor.
pub const QUARTER_DIAGONALS: f64 = 1.0;

/// One part of a shooter node.
#[derive(Clone, Copy, Debug)]
struct Part {
    corners: [DVec3; 4],
    unshot: Rgb,
    centre: DVec3,
    /// `area / pi`.
    area_pi: f64,
    /// Squared distance beyond which the part counts as a differential area.
    far2: f64,
    /// Squared distance beyond which the part counts as its four quarters' differential areas.
    quarter2: f64,
    /// The quarters' centres and `area / pi` (a trapezoid's quarters differ in area).
    quarters: [(DVec3, f64); 4],
}

impl Part {
    fn new(corners: [DVec3; 4], unshot: Rgb) -> Part {
        let area = 0.5
            * (corners[2] - corners[0])
                .cross(corners[3] - corners[1])
                .length();
        let diagonal2 = (corners[2] - corners[0])
            .length_squared()
            .max((corners[3] - corners[1]).length_squared());
        Part {
            corners,
            unshot,
            centre: 0.25 * (corners[0] + corners[1] + corners[2] + corners[3]),
            area_pi: area / std::f64::consts::PI,
            far2: (FAR_DIAGONALS * FAR_DIAGONALS) * diagonal2,
            quarter2: (QUARTER_DIAGONALS * QUARTER_DIAGONALS) * diagonal2,
            quarters: [(0.0, 0.0), (0.5, 0.0), (0.5, 0.5), (0.0, 0.5)].map(|(u, v)| {
                let q = [(u, v), (u + 0.5, v), (u + 0.5, v + 0.5), (u, v + 0.5)]
                    .map(|(a, b)| bilinear(&corners, a, b));
                let area = 0.5 * (q[2] - q[0]).cross(q[3] - q[1]).length();
                (
                    bilinear(&corners, u + 0.25, v + 0.25),
                    area / std::f64::consts::PI,
                )
            }),
        }
    }

    /// `F(dA_x -> part)`: the exact polygon factor near the part, the differential-area one
    /// `cos_r cos_s A / (pi r^2)` beyond [`FAR_DIAGONALS`] (within 4-7 % there, falling as
    /// `1 / r^2`; the weight is a ratio of such sums, whose common bias cancels). `normal` is
    /// the shooter's.
    fn form_factor(&self, x: DVec3, n: DVec3, normal: DVec3) -> f64 {
        let v = self.centre - x;
        let r2 = v.length_squared();
        if r2 > self.far2 {
            return differential_area(v, r2, n, normal, self.area_pi).unwrap_or(0.0);
        }
        if r2 > self.quarter2 {
            return self
                .quarters
                .iter()
                .map(|&(q, a)| {
                    let v = q - x;
                    differential_area(v, v.length_squared(), n, normal, a).unwrap_or(0.0)
                })
                .sum();
        }
        point_to_polygon(x, n, &self.corners).max(0.0)
    }
}

/// The parts of one shot's node, and per channel whether that channel is weighted.
#[derive(Clone, Debug)]
pub struct ShooterParts {
    parts: Vec<Part>,
    mean: Rgb,
    /// Weighted channels: the node's mean is positive and no part is negative (an overshoot's
    /// debt), so the weight is a mean of non-negative ratios.
    channels: [bool; 3],
    centre: DVec3,
    normal: DVec3,
    /// Squared distance under which a receiver is near.
    near2: f64,
    /// The node's corners: a far receiver whose tangent plane cuts them takes the parts' sum.
    corners: [DVec3; 4],
    /// The parts' area centroid and, per channel, the centroid of their unshot power.
    area_centroid: DVec3,
    power_centroid: [DVec3; 3],
    /// Per channel, the least and the largest of the parts' unshot radiosity over the mean.
    bounds: [(f64, f64); 3],
}

impl ShooterParts {
    /// The parts of `node` of polygon `p` from the pushed-and-pulled `hierarchy`. `None` when
    /// weighting cannot change anything: a leaf, or no channel whose parts differ by more than
    /// [`UNIFORM`].
    pub fn of(hierarchy: &Hierarchy, poly: &Polygon, p: usize, node: NodeId) -> Option<Self> {
        let level = (node.level + PART_LEVELS).min(hierarchy.depth(p));
        if level == node.level {
            return None;
        }
        let s = level - node.level;
        let side = 1u32 << s;
        let mut parts: Vec<Part> = Vec::with_capacity((side * side) as usize);
        for dy in 0..side {
            for dx in 0..side {
                let d = NodeId::new(level, (node.x << s) + dx, (node.y << s) + dy);
                parts.push(Part::new(d.corners(poly), hierarchy.unshot(p, d)));
            }
        }
        let mean = hierarchy.unshot(p, node);
        let channels = weighted_channels(&parts, mean);
        if channels == [false; 3] {
            return None;
        }
        if s == 2 {
            parts = merge_uniform_quarters(hierarchy, poly, p, node, &parts, mean, channels);
        }
        Some(ShooterParts::new(
            parts,
            mean,
            channels,
            node.corners(poly),
            node.centre(poly),
            poly.normal,
        ))
    }

    /// The parts of a run of a cut polygon's pieces shot together: the pieces `pieces` (of
    /// `polygons`, each by its descendants [`PART_LEVELS`] down), whose mean unshot radiosity
    /// is `mean`, tiling the quad `corners` with unit normal `normal`. `None` when weighting
    /// cannot change anything (as [`ShooterParts::of`]).
    pub fn of_pieces(
        hierarchy: &Hierarchy,
        polygons: &[Polygon],
        pieces: std::ops::Range<usize>,
        mean: Rgb,
        corners: &[DVec3; 4],
        normal: DVec3,
    ) -> Option<Self> {
        // Each piece's descendants PART_LEVELS down (or its leaves), as a node's parts are.
        let mut parts: Vec<Part> = Vec::new();
        for q in pieces {
            let level = PART_LEVELS.min(hierarchy.depth(q));
            let side = 1u32 << level;
            for y in 0..side {
                for x in 0..side {
                    let d = NodeId::new(level, x, y);
                    parts.push(Part::new(d.corners(&polygons[q]), hierarchy.unshot(q, d)));
                }
            }
        }
        let channels = weighted_channels(&parts, mean);
        if channels == [false; 3] {
            return None;
        }
        let c = *corners;
        let centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
        Some(ShooterParts::new(parts, mean, channels, c, centre, normal))
    }

    /// The parts of a node (or run) with corners `corners`, centre `centre` and unit normal
    /// `normal`, with their centroids and per-channel bounds for the far weight.
    fn new(
        parts: Vec<Part>,
        mean: Rgb,
        channels: [bool; 3],
        corners: [DVec3; 4],
        centre: DVec3,
        normal: DVec3,
    ) -> ShooterParts {
        let c = corners;
        let diagonal = (c[2] - c[0]).length().max((c[3] - c[1]).length());
        let area: f64 = parts.iter().map(|d| d.area_pi).sum();
        let area_centroid = parts.iter().map(|d| d.area_pi * d.centre).sum::<DVec3>() / area;
        let power_centroid = std::array::from_fn(|k| {
            let w: f64 = parts.iter().map(|d| d.area_pi * d.unshot[k]).sum();
            if channels[k] && w > 0.0 {
                parts
                    .iter()
                    .map(|d| d.area_pi * d.unshot[k] * d.centre)
                    .sum::<DVec3>()
                    / w
            } else {
                area_centroid
            }
        });
        let bounds = std::array::from_fn(|k| {
            if !channels[k] {
                return (1.0, 1.0);
            }
            parts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                    let r = d.unshot[k] / mean[k];
                    (lo.min(r), hi.max(r))
                })
        });
        ShooterParts {
            parts,
            mean,
            channels,
            centre,
            normal,
            near2: (NEAR_SIZES * diagonal).powi(2),
            corners,
            area_centroid,
            power_centroid,
            bounds,
        }
    }

    /// Per channel, the weight of a receiver at `x` with unit normal `n` (the module doc): the
    /// parts' sum near the node or where the receiver's tangent plane cuts it, the first-order
    /// term beyond. `None` when it sees none of the node in front of its tangent plane.
    pub fn weight(&self, x: DVec3, n: DVec3) -> Option<Rgb> {
        if (x - self.centre).length_squared() > self.near2
            && self.corners.iter().all(|&c| n.dot(c - x) > 0.0)
        {
            if let Some(w) = self.far_weight(x, n) {
                return Some(w);
            }
        }
        let mut total = 0.0;
        let mut sum = [0.0; 3];
        for part in &self.parts {
            let f = part.form_factor(x, n, self.normal);
            total += f;
            for (s, u) in sum.iter_mut().zip(part.unshot) {
                *s += u * f;
            }
        }
        if total <= 0.0 {
            return None;
        }
        Some(std::array::from_fn(|k| {
            if self.channels[k] {
                sum[k] / (self.mean[k] * total)
            } else {
                1.0
            }
        }))
    }

    /// The first-order weight of a far receiver (the module doc): `1 + g . (c_u - c_a)`, `g`
    /// the gradient of `ln F_dA` in the point shot from at the area centroid. With `v = c_a -
    /// x`, `F_dA ~ (n . v) (-m . v) / |v|^4` and the step in the node's plane (`m . step =
    /// 0`), `g . step = (n . step) / (n . v) - 4 (v . step) / |v|^2`. `None` where either
    /// cosine is not positive or a channel's term moves the weight by more than
    /// [`FAR_LINEAR`]: the caller then takes the parts' sum.
    fn far_weight(&self, x: DVec3, n: DVec3) -> Option<Rgb> {
        let v = self.area_centroid - x;
        let (cos_r, cos_s) = (n.dot(v), -self.normal.dot(v));
        if cos_r <= 0.0 || cos_s <= 0.0 {
            return None;
        }
        let r2 = v.length_squared();
        let mut w = [1.0; 3];
        for (k, w) in w.iter_mut().enumerate().filter(|(k, _)| self.channels[*k]) {
            let step = self.power_centroid[k] - self.area_centroid;
            let (lo, hi) = self.bounds[k];
            *w = (1.0 + n.dot(step) / cos_r - 4.0 * v.dot(step) / r2).clamp(lo, hi);
            if (*w - 1.0).abs() > FAR_LINEAR {
                return None;
            }
        }
        Some(w)
    }
}

/// Per channel, whether `parts` are weighted against their node's `mean`: the mean is
/// positive, no part is negative (an overshoot's debt), so the weight is a mean of
/// non-negative ratios, and some part differs from the mean by more than [`UNIFORM`] of it (a
/// channel whose parts all lie within that moves no weight by more).
fn weighted_channels(parts: &[Part], mean: Rgb) -> [bool; 3] {
    std::array::from_fn(|k| {
        let spread = parts
            .iter()
            .map(|d| (d.unshot[k] - mean[k]).abs())
            .fold(0.0, f64::max);
        mean[k] > 0.0 && parts.iter().all(|d| d.unshot[k] >= 0.0) && spread > UNIFORM * mean[k]
    })
}

/// The 16 parts of a node two levels down (row-major, 4 x 4; a node two levels above its
/// polygon's leaves, so its parts are those leaves), with each quarter whose four
/// parts lie within [`UNIFORM`] of the node's mean of each other taken as one part: the same
/// weights to that tolerance at a quarter of the cost where the node varies along a line.
fn merge_uniform_quarters(
    hierarchy: &Hierarchy,
    poly: &Polygon,
    p: usize,
    node: NodeId,
    parts: &[Part],
    mean: Rgb,
    channels: [bool; 3],
) -> Vec<Part> {
    let mut out = Vec::with_capacity(parts.len());
    for child in node.children() {
        let (qx, qy) = (child.x - 2 * node.x, child.y - 2 * node.y);
        let own = [(0, 0), (1, 0), (0, 1), (1, 1)]
            .map(|(dx, dy)| parts[((2 * qy + dy) * 4 + 2 * qx + dx) as usize]);
        let uniform = (0..3).all(|k| {
            !channels[k] || {
                let (lo, hi) = own
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                        (lo.min(d.unshot[k]), hi.max(d.unshot[k]))
                    });
                hi - lo <= UNIFORM * mean[k]
            }
        });
        if uniform {
            out.push(Part::new(child.corners(poly), hierarchy.unshot(p, child)));
        } else {
            out.extend(own);
        }
    }
    out
}

/// Scales `weights` (one per delivering link, per channel) so that `sum a f w` equals
/// `sum a f` in every channel: the shot delivers what its unweighted links would. `af[i]` is
/// link `i`'s `area * form factor`.
pub fn normalise(weights: &mut [Rgb], af: &[f64]) {
    for k in 0..3 {
        let (mut plain, mut weighted) = (0.0, 0.0);
        for (w, &a) in weights.iter().zip(af) {
            plain += a;
            weighted += a * w[k];
        }
        if weighted > 0.0 && plain > 0.0 {
            let s = plain / weighted;
            for w in weights.iter_mut() {
                w[k] *= s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    /// A unit emitter in z = 0 facing +z, depth 3 (8 x 8 leaves).
    fn emitter() -> (Scene, Hierarchy) {
        let (scene, s) = crate::radiosity::hierarchy::tests::unit_emitter();
        let h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(h.depth(0), 3);
        (scene, h)
    }

    /// The root with its half `u > 0.5` shot (dark), the other half at the emission.
    fn half_dark() -> (Scene, Hierarchy) {
        let (scene, mut h) = emitter();
        for y in 0..2 {
            h.mark_shot(0, NodeId::new(1, 1, y));
        }
        (scene, h)
    }

    #[test]
    fn a_uniform_node_and_a_leaf_are_not_weighted() {
        let (scene, h) = emitter();
        let poly = &scene.polygons[0];
        assert!(ShooterParts::of(&h, poly, 0, NodeId::ROOT).is_none());
        assert!(ShooterParts::of(&h, poly, 0, NodeId::new(3, 2, 5)).is_none());
        let (scene, h) = half_dark();
        assert!(ShooterParts::of(&h, &scene.polygons[0], 0, NodeId::ROOT).is_some());
    }

    /// A node two levels above its polygon's leaves takes those leaves as its parts, each
    /// quarter whose four leaves agree taken as one: here three uniform quarters (one of them
    /// dark) and one half dark, 3 + 4 parts. Close above the node the weight is the exact
    /// transfer from the 16 leaves (each valued here by its own polygon factor) within 2e-3:
    /// the merged quarters are valued by the polygon factor, which adds over their leaves, and
    /// the leaves farther than their diagonal by their quarters' differential areas (measured:
    /// 7e-5 above the middle; 1.4e-3 above the dark quarter, whose small weight comes all from
    /// farther leaves). Merging the half-dark quarter as one part would put the receiver above
    /// it tens of percent off.
    #[test]
    fn uniform_quarters_merge_and_keep_the_leaves_transfer() {
        let (scene, mut h) = emitter();
        let node = NodeId::new(1, 0, 0);
        h.mark_shot(0, NodeId::new(2, 0, 1));
        for y in 0..2 {
            h.mark_shot(0, NodeId::new(3, 2, y));
        }
        let poly = &scene.polygons[0];
        let parts = ShooterParts::of(&h, poly, 0, node).unwrap();
        assert_eq!(parts.parts.len(), 7);
        let down = v(0.0, 0.0, -1.0);
        for x in [v(0.25, 0.25, 0.05), v(0.1, 0.4, 0.08), v(0.4, 0.1, 0.03)] {
            let (mut sum, mut total) = (0.0, 0.0);
            for y in 0..4 {
                for x_ in 0..4 {
                    let leaf = NodeId::new(3, x_, y);
                    let f = point_to_polygon(x, down, &leaf.corners(poly));
                    sum += h.unshot(0, leaf)[0] * f;
                    total += f;
                }
            }
            let want = sum / (h.unshot(0, node)[0] * total);
            let got = parts.weight(x, down).unwrap()[0];
            println!("at {x}: weight {got:.6} against the leaves' {want:.6}");
            assert!((got - want).abs() <= 2e-3 * want, "at {x}: {got} vs {want}");
        }
    }

    /// A receiver close above the lit half takes the exact transfer from the parts: the
    /// weight times the node's mean and its whole factor is the sum over the lit parts'
    /// factors (the `f64` polygon factor, independently summed here). Above the dark half it
    /// takes almost nothing, and far above the middle the weight is 1.
    #[test]
    fn near_receivers_take_the_parts_transfer() {
        let (scene, h) = half_dark();
        let poly = &scene.polygons[0];
        let parts = ShooterParts::of(&h, poly, 0, NodeId::ROOT).unwrap();
        let mean = h.unshot(0, NodeId::ROOT)[0];
        assert!((mean - 0.5).abs() < 1e-12, "{mean}");
        let down = v(0.0, 0.0, -1.0);
        // 0.1 above the lit half (u < 0.5) facing down: within two part diagonals of the
        // nearest parts, so every part near it is valued by the polygon factor.
        let x = v(0.25, 0.5, 0.1);
        let whole = point_to_polygon(x, down, &NodeId::ROOT.corners(poly));
        let lit: f64 = (0..2)
            .map(|y| point_to_polygon(x, down, &NodeId::new(1, 0, y).corners(poly)))
            .sum();
        let w = parts.weight(x, down).unwrap();
        let got = w[0] * mean * whole;
        let want = 1.0 * lit;
        assert!((got / want - 1.0).abs() < 5e-3, "{got} against {want}");
        assert!(w[0] > 1.5, "{w:?}");
        // Above the dark half: the lit half is seen at a grazing angle only.
        let w = parts.weight(v(0.75, 0.5, 0.1), down).unwrap();
        assert!(w[0] < 0.5, "{w:?}");
        // Above the middle, symmetric: weight 1.
        let w = parts.weight(v(0.5, 0.5, 0.3), down).unwrap();
        assert!((w[0] - 1.0).abs() < 1e-9, "{w:?}");
        // Behind the node's plane: it sees nothing of it.
        assert!(parts.weight(v(0.25, 0.5, -0.1), down).is_none());
    }

    /// The exact weight of a receiver at `x` facing `n` under [`half_dark`]'s root: the lit
    /// half's polygon factor (its unshot radiosity 1) over the mean 0.5 times the whole's,
    /// each clipped at the receiver's tangent plane.
    fn half_dark_exact(x: DVec3, n: DVec3) -> f64 {
        let (scene, _) = half_dark();
        let poly = &scene.polygons[0];
        let lit: f64 = (0..2)
            .map(|y| point_to_polygon(x, n, &NodeId::new(1, 0, y).corners(poly)))
            .sum();
        lit / (0.5 * point_to_polygon(x, n, &NodeId::ROOT.corners(poly)))
    }

    /// Beyond two diagonals a receiver takes the first-order term of the parts' transfer:
    /// against the exact transfer (the polygon factors, summed independently), within twice
    /// the square of the first-order correction (the order of the term it leaves out;
    /// measured up to 1.15 times it), and closer to it than no weight at all. The ratio of the
    /// factors from the two centroids instead, another first-order form, missed half of the
    /// first case (1.0139 against 1.0267). Above the lit half, beside the node facing it, and
    /// above its middle (where the gradient along the node is zero and so is the correction).
    #[test]
    fn far_receivers_take_the_first_order_term_of_the_parts_transfer() {
        let (scene, h) = half_dark();
        let parts = ShooterParts::of(&h, &scene.polygons[0], 0, NodeId::ROOT).unwrap();
        let down = v(0.0, 0.0, -1.0);
        let cases = [
            (v(0.25, 0.5, 3.0), down),
            (v(0.25, 0.5, 6.0), down),
            (v(1.0, 0.5, 3.5), down),
            (v(-10.0, 0.5, 3.0), v(1.0, 0.0, -0.3).normalize()),
            (v(0.5, 0.5, 3.0), down),
        ];
        for (x, n) in cases {
            let exact = half_dark_exact(x, n);
            let w = parts.weight(x, n).unwrap()[0];
            let first = (w - 1.0).abs();
            assert!(first <= FAR_LINEAR, "{x}: {w}");
            assert!(
                (w - exact).abs() <= 2.0 * first * first + 1e-12,
                "{x}: {w} against {exact}"
            );
            assert!(
                (w - exact).abs() <= (1.0 - exact).abs() + 1e-12,
                "{x}: {w} against {exact}"
            );
        }
        // Above the middle the correction vanishes.
        assert!((parts.weight(v(0.5, 0.5, 3.0), down).unwrap()[0] - 1.0).abs() < 1e-12);
    }

    /// Where the first-order term would move the weight by more than [`FAR_LINEAR`], or the
    /// receiver's tangent plane cuts the node, a far receiver takes the parts' sum: within
    /// the near receivers' 0.5 % of the exact transfer.
    #[test]
    fn far_receivers_beyond_the_linear_range_or_cutting_the_node_take_the_parts_sum() {
        let (scene, h) = half_dark();
        let parts = ShooterParts::of(&h, &scene.polygons[0], 0, NodeId::ROOT).unwrap();
        // Low beside the lit edge, facing the node: the lit half is much nearer than the
        // dark one, far from linear (the first-order term says 1.34, outside the range).
        let low = (v(-2.5, 0.5, 0.3), v(1.0, 0.0, 0.0));
        // Far, facing along the node's plane with its tangent plane through the middle: it
        // sees only the lit half (weight 2).
        let cut = (v(0.5, 0.5, 3.0), v(-1.0, 0.0, 0.0));
        for (x, n) in [low, cut] {
            assert!((x - v(0.5, 0.5, 0.0)).length() > NEAR_SIZES * 2f64.sqrt());
            let exact = half_dark_exact(x, n);
            let w = parts.weight(x, n).unwrap()[0];
            assert!((w / exact - 1.0).abs() < 5e-3, "{x}: {w} against {exact}");
        }
        let (x, n) = low;
        assert!(parts.far_weight(x, n).is_none());
        let (x, n) = cut;
        assert!((parts.weight(x, n).unwrap()[0] - 2.0).abs() < 5e-3);
    }

    /// The far parts' differential-area factor against the polygon factor: within 8 % where
    /// it takes over (measured 4.2 % along the normal, 6.7 % at 72 degrees), falling as
    /// `1 / r^2` beyond.
    /// A corner part of [`half_dark`]'s node two levels down, its diagonal and its polygon's
    /// normal; and the directions the factor tests look at it from (along the normal, 37 and
    /// 72 degrees off it), receivers facing down.
    fn corner_part() -> (Part, f64, DVec3) {
        let (scene, h) = half_dark();
        let poly = &scene.polygons[0];
        let d = NodeId::new(2, 0, 0);
        let part = Part::new(d.corners(poly), h.unshot(0, d));
        let diagonal = (part.corners[2] - part.corners[0]).length();
        (part, diagonal, poly.normal)
    }
    const DIRECTIONS: [(f64, f64); 3] = [(0.0, 1.0), (0.6, 0.8), (0.9, 0.3)];

    #[test]
    fn far_parts_are_differential_areas_within_eight_percent() {
        let (part, diagonal, normal) = corner_part();
        let down = v(0.0, 0.0, -1.0);
        for (dx, dz) in DIRECTIONS {
            let error = |diagonals: f64| {
                let x = part.centre + v(dx, 0.0, dz).normalize() * (diagonals * diagonal);
                let exact = point_to_polygon(x, down, &part.corners);
                part.form_factor(x, down, normal) / exact - 1.0
            };
            let (near, far) = (error(FAR_DIAGONALS * 1.0001), error(2.0 * FAR_DIAGONALS));
            assert!(near.abs() < 0.08, "{near}");
            assert!(far.abs() < 0.3 * near.abs() + 1e-3, "{far} against {near}");
        }
    }

    /// Between [`QUARTER_DIAGONALS`] and [`FAR_DIAGONALS`] the quarters' differential areas
    /// against the polygon factor: within 8 % where they take over (measured 3.2 % along the
    /// normal, 0.5 % at 37 degrees, 7.9 % at 72; one differential area: 17, 0.5 and 23 %), and
    /// closer to it than the whole part's one differential area there.
    #[test]
    fn near_parts_are_their_quarters_differential_areas_within_eight_percent() {
        let (part, diagonal, normal) = corner_part();
        let down = v(0.0, 0.0, -1.0);
        for (dx, dz) in DIRECTIONS {
            let x =
                part.centre + v(dx, 0.0, dz).normalize() * (QUARTER_DIAGONALS * 1.0001 * diagonal);
            let exact = point_to_polygon(x, down, &part.corners);
            let quarters = part.form_factor(x, down, normal) / exact - 1.0;
            let v = part.centre - x;
            let one = differential_area(v, v.length_squared(), down, normal, part.area_pi).unwrap()
                / exact
                - 1.0;
            assert!(quarters.abs() < 0.08, "{quarters}");
            assert!(quarters.abs() < one.abs(), "{quarters} against {one}");
        }
    }

    #[test]
    fn a_trapezoids_quarters_hold_its_area_the_wide_end_more() {
        // Bases 2 (y = 0) and 1 (y = 1), area 1.5: the quarters along the wide base hold
        // 7/16 each (bases 2 and 1.5, height 0.5, halved), those along the narrow one 5/16.
        let c = [
            v(0.0, 0.0, 0.0),
            v(2.0, 0.0, 0.0),
            v(1.5, 1.0, 0.0),
            v(0.5, 1.0, 0.0),
        ];
        let part = Part::new(c, [1.0; 3]);
        let pi = std::f64::consts::PI;
        let areas: Vec<f64> = part.quarters.iter().map(|&(_, a)| a * pi).collect();
        assert!((areas.iter().sum::<f64>() - 1.5).abs() < 1e-12, "{areas:?}");
        for (a, sixteenths) in areas.iter().zip([7.0, 7.0, 5.0, 5.0]) {
            assert!((a - sixteenths / 16.0).abs() < 1e-12, "{areas:?}");
        }
    }

    #[test]
    fn normalised_weights_deliver_what_the_plain_links_do() {
        let mut w = vec![[2.0, 1.0, 0.5], [1.0, 1.0, 1.0], [0.25, 3.0, 1.0]];
        let af = [0.1, 0.7, 0.2];
        normalise(&mut w, &af);
        for k in 0..3 {
            let delivered: f64 = w.iter().zip(&af).map(|(w, a)| a * w[k]).sum();
            assert!((delivered - 1.0).abs() < 1e-12, "channel {k}: {delivered}");
        }
        // The ratios between links stay.
        assert!((w[0][0] / w[1][0] - 2.0).abs() < 1e-12);
    }
}
