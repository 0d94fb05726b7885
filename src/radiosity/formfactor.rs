//! The analytic differential-area-to-polygon form factor in `f64` (docs/method.md, section 1.5): the
//! twin of `shaders/formfactor.glsl`, used by tests and the reference solver. Also the paper's
//! 2048-entry acos table (an option, not the default) and the closed-form oracles from Howell's
//! catalogue that tests across the crate compare against.
//!
//! Invariants: every function here is pure and returns a finite value for finite input (no NaN
//! from zero-length edges, receivers on edges or vertices, polygons below the horizon, or any
//! scale); the form factor is *signed*: positive when the polygon's front (the side its Newell
//! normal points to, i.e. its corners are counter-clockwise seen from there) faces the receiver,
//! negative when its back does. Callers that want a physical value clamp at 0.
//!
//! Structure (mirrored line for line by the shader): the corners are made relative to the
//! receiver (`R = P - x`), clipped against the receiver's tangent plane (Sutherland-Hodgman,
//! keeping `R . n >= 0`) and the clipped polygon's edges are summed as they are produced, so no
//! clipped-vertex array is stored (in the shader that keeps everything in registers).

use glam::DVec3;
use std::f64::consts::{FRAC_PI_2, PI};

/// How polygon edge angles are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AcosMode {
    /// `atan2(|R_g x R_g+1|, R_g . R_g+1)`: exact to rounding (the default).
    Exact,
    /// The paper's 16-bit lookup table ([`AcosTable::paper`]).
    Table,
}

/// An edge whose ends are seen in opposite directions (`d < 0`) with the sine of the angle
/// between them at most this is taken to pass through the receiver, and gets its exact limit.
/// In `f64` the rounding of `R x R'` for a receiver on an edge is a few 1e-16 relative, so 1e-12
/// only catches receivers within ~1e-12 (relative to the edge's distance) of the edge; a receiver
/// 1e-9 away still uses the regular formula, and the two agree to ~1e-9 (tested).
const ON_EDGE_SINE: f64 = 1e-12;

/// `F(dA at x with unit normal n -> polygon corners)`, the differential-area-to-polygon form
/// factor, signed (see the module doc): `>= 0` for a polygon whose front faces the receiver.
///
/// `corners`: 3 or more, counter-clockwise seen from the polygon's front. Repeated corners
/// (a triangle passed as a quad with `corners[3] == corners[2]`) contribute exactly 0. The part of
/// the polygon below the receiver's tangent plane is clipped away first; a polygon entirely below
/// gives 0. A receiver on an edge gets the limit approached from the polygon's front within the
/// tangent plane (a floor point under a unit wall's edge midpoint gives 0.5). A receiver exactly
/// on a vertex has no unique limit (it depends on the approach direction); the two edges meeting
/// there then contribute 0.
/// The differential-area factor from a receiving point (unit normal `n`) to a small patch at
/// offset `v` from it (`r2 = |v|^2`, the patch's unit normal `m`, its area over pi `area_pi`):
/// `cos_r cos_s A / (pi r^2) = (n.v)(-m.v) area_pi / r^4`. `None` where either faces away.
pub fn differential_area(v: DVec3, r2: f64, n: DVec3, m: DVec3, area_pi: f64) -> Option<f64> {
    let (cos_r, cos_s) = (n.dot(v), -m.dot(v));
    (cos_r > 0.0 && cos_s > 0.0).then(|| cos_r * cos_s * area_pi / (r2 * r2))
}

pub fn point_to_polygon(x: DVec3, n: DVec3, corners: &[DVec3]) -> f64 {
    polygon_sum(x, n, corners, &|c_len: f64, d: f64, _r_lens: f64| {
        c_len.atan2(d)
    })
}

/// Same as [`point_to_polygon`], with the edge angles read from the paper's acos table
/// (`cosine = d / (|R_g| |R_g+1|)`, clamped to [-1, 1]). Clipping, the zero-length guards and the
/// on-edge limit are the same.
pub fn point_to_polygon_table(x: DVec3, n: DVec3, corners: &[DVec3], table: &AcosTable) -> f64 {
    polygon_sum(x, n, corners, &|_c_len: f64, d: f64, r_lens: f64| {
        table.acos(d / r_lens)
    })
}

/// The sum over the clipped polygon's edges; `angle(|c|, d, |R_g||R_g+1|)` gives an edge's angle.
/// Twin of `ff_point_polygon` in the shader.
fn polygon_sum(x: DVec3, n: DVec3, corners: &[DVec3], angle: &dyn Fn(f64, f64, f64) -> f64) -> f64 {
    let len = corners.len();
    if len < 3 {
        return 0.0;
    }
    let r = |i: usize| corners[i % len] - x;
    // Newell normal of the unclipped polygon (sum of R_g x R_g+1, twice its vector area); only its
    // direction is used, to pick the side an on-edge limit is approached from.
    let front = (0..len).fold(DVec3::ZERO, |acc, i| acc + r(i).cross(r(i + 1)));
    let mut walk = Walk {
        n,
        front,
        angle,
        first: DVec3::ZERO,
        prev: DVec3::ZERO,
        count: 0,
        sum: 0.0,
    };
    for i in 0..len {
        walk.clip_edge(r(i), r(i + 1));
    }
    walk.close();
    // With R_g x R_g+1 a front-facing polygon's edges wind clockwise around n, so the sum is
    // negative for it; the minus makes front-facing positive.
    -walk.sum / (2.0 * PI)
}

/// Sutherland-Hodgman against the tangent plane, streaming: each clipped vertex is summed with the
/// one before as soon as it is produced. Twin of `FfWalk` in the shader.
struct Walk<'a> {
    n: DVec3,
    front: DVec3,
    angle: &'a dyn Fn(f64, f64, f64) -> f64,
    first: DVec3,
    prev: DVec3,
    count: usize,
    sum: f64,
}

impl Walk<'_> {
    /// One input edge `a -> b` (relative to the receiver): emits `a` if it is above the plane and
    /// the crossing point if the edge crosses it.
    fn clip_edge(&mut self, a: DVec3, b: DVec3) {
        let ha = a.dot(self.n);
        let hb = b.dot(self.n);
        if ha >= 0.0 {
            self.emit(a);
        }
        if (ha >= 0.0) != (hb >= 0.0) {
            // ha and hb have opposite signs, so ha - hb is nonzero and t is in [0, 1].
            self.emit(a + (b - a) * (ha / (ha - hb)));
        }
    }

    fn emit(&mut self, v: DVec3) {
        if self.count == 0 {
            self.first = v;
        } else {
            self.sum += edge_term(self.prev, v, self.n, self.front, self.angle);
        }
        self.prev = v;
        self.count += 1;
    }

    fn close(&mut self) {
        if self.count > 1 {
            self.sum += edge_term(self.prev, self.first, self.n, self.front, self.angle);
        }
    }
}

/// `n . unit(a x b) * angle(a, b)` for one edge `a -> b` of the clipped polygon, `a`, `b` relative
/// to the receiver, written as `(n . c) * angle / |c|`. Twin of `ff_edge_term`.
fn edge_term(
    a: DVec3,
    b: DVec3,
    n: DVec3,
    front: DVec3,
    angle: &dyn Fn(f64, f64, f64) -> f64,
) -> f64 {
    // In f64 a x b keeps ~1e-16 relative; the f32 shader takes the same vector as
    // R_a x (o_b - o_a) from the shooter's exact offsets (ff_edge_term_rel in formfactor.glsl),
    // which does not cancel for shooters much smaller than their distance.
    let c = a.cross(b);
    let c_len = c.length();
    let d = a.dot(b);
    let r_lens = a.length() * b.length();
    if d < 0.0 && c_len <= ON_EDGE_SINE * r_lens {
        // The receiver lies on the edge. Moving it by delta gives c -> (b - a) x delta and the
        // angle -> pi. After clipping such an edge lies in the tangent plane (both ends have
        // R . n >= 0 and an interior point has 0), so delta within the tangent plane and across
        // the edge is +-(n x e) and unit(c) -> +-n: the term tends to +-pi. Approaching from
        // the polygon's front picks the sign of front . (n x e); a polygon lying in the tangent
        // plane (front . (n x e) = 0) gets 0, the mean of both sides.
        let s = front.dot(n.cross(b - a));
        return if s > 0.0 {
            PI
        } else if s < 0.0 {
            -PI
        } else {
            0.0
        };
    }
    if c_len == 0.0 {
        // A zero-length edge, a vertex on the receiver, or both ends seen in the same direction:
        // the angle is 0 (or, at a vertex, has no unique limit); the term is 0.
        return 0.0;
    }
    // c_len > 0 implies both |a| and |b| > 0, so `angle` never divides by zero.
    n.dot(c) * angle(c_len, d, r_lens) / c_len
}

/// The paper's acos lookup table: 2048 16-bit entries with linear interpolation, made non-uniform
/// by raising the input to the fourth power before the lookup.
///
/// The paper (section 3.1) says it takes "the ArcCos input to the fourth power prior to lookup"
/// and "the cubed root of each value when computing the lookup table". Those two are inconsistent:
/// an index `t = c^4` needs entries `acos(t^(1/4))`; a cube root at build time would pair with a
/// cube at lookup, and the literal mix returns `acos(c^(4/3))`, wrong by up to 0.2 rad (measured in
/// the tests). We keep the operation the paper describes at run time (the fourth power, two
/// multiplies in a fragment program) and make the build its inverse (the fourth root):
///
/// - entry `k` (0..2048) holds `round(acos((k / 2047)^(1/4)) / scale)`, `scale = (pi/2) / 65535`
///   (so the 16-bit range spans exactly [0, pi/2]; entry 0 is 65535, entry 2047 is 0);
/// - lookup: `t = |c|^4`, position `t * 2047`, linear interpolation between the two entries
///   around it, times `scale`; for `c < 0`, `pi - that` (a fourth power loses the sign, so the
///   table covers |c| in [0, 1] and the symmetry `acos(-c) = pi - acos(c)` covers the rest).
///
/// The mapping crowds samples towards `|c| = 1` (4x denser there than a uniform table), where
/// `acos` is least linear and where far receivers' small angles live; there its error is still a
/// square root, `0.25 * sqrt(1 / (2 * 2047)) = 3.9e-3` rad at worst (uniform: 7.8e-3). The price
/// is near `|c| = 0`: `t = c^4` is flat there, the first interval spans `|c|` in [0, 0.149], and
/// the error reaches 0.070 rad around `|c| = 0.09` (uniform: 1.2e-5), which moves a near
/// receiver's F by up to ~5 % (all measured in the tests). Hence an option, not the default.
///
/// To mirror [`AcosTable::acos`] on the GPU, the including shader's `ff_acos_table` must apply the
/// same mapping to [`AcosTable::entries`]; as an `R16_UNORM` texture an entry reads as
/// `entry / 65535`, so the angle is `texel * pi/2`.
#[derive(Clone, Debug)]
pub struct AcosTable {
    entries: Vec<u16>,
    /// The lookup raises |c| to this power; the build takes this root.
    lookup_power: i32,
}

impl AcosTable {
    /// Number of entries.
    pub const LEN: usize = 2048;
    /// The power |cosine| is raised to before the lookup.
    pub const LOOKUP_POWER: i32 = 4;

    /// The paper's table, in the reading explained on [`AcosTable`].
    pub fn paper() -> AcosTable {
        Self::build(Self::LOOKUP_POWER, 1.0 / f64::from(Self::LOOKUP_POWER))
    }

    /// A table looked up at `|c|^lookup_power` whose entry `k` is `acos((k/2047)^build_root)`.
    /// Consistent only when `build_root = 1 / lookup_power`; other pairs exist to measure the
    /// paper's readings.
    fn build(lookup_power: i32, build_root: f64) -> AcosTable {
        let scale = FRAC_PI_2 / f64::from(u16::MAX);
        let last = (Self::LEN - 1) as f64;
        let entries = (0..Self::LEN)
            .map(|k| {
                let cosine = (k as f64 / last).powf(build_root);
                // acos of [0, 1] is in [0, pi/2], so the rounded value fits in u16.
                (cosine.acos() / scale)
                    .round()
                    .clamp(0.0, f64::from(u16::MAX)) as u16
            })
            .collect();
        AcosTable {
            entries,
            lookup_power,
        }
    }

    /// `acos(cosine)` by lookup with linear interpolation; `cosine` is clamped to [-1, 1] (NaN
    /// reads as 0, i.e. pi/2).
    pub fn acos(&self, cosine: f64) -> f64 {
        let c = if cosine.is_nan() {
            0.0
        } else {
            cosine.clamp(-1.0, 1.0)
        };
        let t = c.abs().powi(self.lookup_power);
        let position = t * (Self::LEN - 1) as f64;
        let i = (position.floor() as usize).min(Self::LEN - 2);
        let f = position - i as f64;
        let lo = f64::from(self.entries[i]);
        let hi = f64::from(self.entries[i + 1]);
        let angle = (lo + (hi - lo) * f) * self.scale();
        if c < 0.0 {
            PI - angle
        } else {
            angle
        }
    }

    /// The 2048 16-bit entries, for upload to the GPU (entry `k` is at `|c|^4 = k / 2047`).
    pub fn entries(&self) -> &[u16] {
        &self.entries
    }

    /// The value of one u16 unit in radians: `entry * scale` is the angle.
    pub fn scale(&self) -> f64 {
        FRAC_PI_2 / f64::from(u16::MAX)
    }
}

/// Closed-form view factors (Howell's catalogue numbering), the oracles of docs/method.md (section 2.1).
pub mod closed_form {
    use std::f64::consts::PI;

    /// C-11: between directly opposed parallel `a x b` rectangles at gap `c`.
    pub fn parallel_rectangles(a: f64, b: f64, c: f64) -> f64 {
        let (x, y) = (a / c, b / c);
        let (x2, y2) = (x * x, y * y);
        let (sx, sy) = ((1.0 + x2).sqrt(), (1.0 + y2).sqrt());
        let log_term = 0.5 * ((1.0 + x2) * (1.0 + y2) / (1.0 + x2 + y2)).ln();
        2.0 / (PI * x * y)
            * (log_term + x * sy * (x / sy).atan() + y * sx * (y / sx).atan()
                - x * x.atan()
                - y * y.atan())
    }

    /// C-14: from the `w x l` rectangle to the `h x l` one, perpendicular, sharing the edge `l`.
    pub fn perpendicular_rectangles(l: f64, w: f64, h: f64) -> f64 {
        let (w, h) = (w / l, h / l);
        let (w2, h2) = (w * w, h * h);
        let s2 = w2 + h2;
        let s = s2.sqrt();
        let a = (1.0 + w2) * (1.0 + h2) / (1.0 + s2);
        let b = w2 * (1.0 + s2) / ((1.0 + w2) * s2);
        let c = h2 * (1.0 + s2) / ((1.0 + h2) * s2);
        // ln of the product, taken as a sum of logs so the powers cannot overflow.
        let log_term = a.ln() + w2 * b.ln() + h2 * c.ln();
        1.0 / (PI * w)
            * (w * (1.0 / w).atan() + h * (1.0 / h).atan() - s * (1.0 / s).atan() + 0.25 * log_term)
    }

    /// B-3: from a differential element to a parallel `a x b` rectangle at distance `c` whose
    /// corner lies on the element's normal.
    pub fn element_to_corner_rectangle(a: f64, b: f64, c: f64) -> f64 {
        let (a, b) = (a / c, b / c);
        let (sa, sb) = ((1.0 + a * a).sqrt(), (1.0 + b * b).sqrt());
        1.0 / (2.0 * PI) * (a / sa * (b / sa).atan() + b / sb * (a / sb).atan())
    }

    /// From a differential element to a coaxial parallel disk of radius `r` at height `h`.
    pub fn element_to_coaxial_disk(r: f64, h: f64) -> f64 {
        r * r / (r * r + h * h)
    }
}

#[cfg(test)]
mod tests {
    use super::closed_form::*;
    use super::*;

    const Z: DVec3 = DVec3::Z;

    /// Corners `o, o+u, o+u+v, o+v`: counter-clockwise seen from `u x v`, their front.
    fn rect(o: DVec3, u: DVec3, v: DVec3) -> [DVec3; 4] {
        [o, o + u, o + u + v, o + v]
    }

    fn reversed(c: &[DVec3]) -> Vec<DVec3> {
        c.iter().rev().copied().collect()
    }

    /// Gauss-Legendre nodes and weights on [0, 1] (Newton on P_n from the Chebyshev guesses).
    fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
                let mut dp = 1.0;
                for _ in 0..100 {
                    let (mut p0, mut p1) = (1.0, x);
                    for k in 2..=n {
                        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                        p0 = p1;
                        p1 = p2;
                    }
                    dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                    let dx = p1 / dp;
                    x -= dx;
                    if dx.abs() < 1e-16 {
                        break;
                    }
                }
                let w = 2.0 / ((1.0 - x * x) * dp * dp);
                (0.5 * (x + 1.0), 0.5 * w)
            })
            .collect()
    }

    /// Area-averaged `F(receiver rectangle -> shooter)` by `nodes x nodes` Gauss-Legendre:
    /// receiver `o + s u + t v`, s, t in [0, 1], normal `unit(u x v)`.
    fn rect_to_polygon(o: DVec3, u: DVec3, v: DVec3, shooter: &[DVec3], nodes: usize) -> f64 {
        let n = u.cross(v).normalize();
        let gl = gauss_legendre(nodes);
        let mut sum = 0.0;
        for &(s, ws) in &gl {
            for &(t, wt) in &gl {
                sum += ws * wt * point_to_polygon(o + s * u + t * v, n, shooter);
            }
        }
        sum
    }

    /// xorshift64*: a tiny deterministic RNG for the sweeps.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        /// Uniform in [-1, 1).
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
        fn vec(&mut self) -> DVec3 {
            DVec3::new(self.unit(), self.unit(), self.unit())
        }
    }

    // Closed forms against docs/method.md (section 2.1): these are recomputed to >= 10 digits, so 1e-9 (7e-7 where
    // only 7 digits are given).
    #[test]
    fn closed_forms_match_oracles() {
        assert!((parallel_rectangles(1.0, 1.0, 1.0) - 0.1998248957).abs() < 1e-9);
        assert!((parallel_rectangles(2.0, 3.0, 1.0) - 0.4755764).abs() < 7e-7);
        assert!((perpendicular_rectangles(1.0, 1.0, 1.0) - 0.2000437761).abs() < 1e-9);
        assert!((perpendicular_rectangles(1.0, 1.0, 2.0) - 0.2328526).abs() < 7e-7);
        assert!((element_to_corner_rectangle(1.0, 1.0, 1.0) - 0.1385316060).abs() < 1e-9);
        assert!((4.0 * element_to_corner_rectangle(1.0, 1.0, 1.0) - 0.5541264240).abs() < 1e-9);
        assert!((element_to_coaxial_disk(1.0, 1.0) - 0.5).abs() < 1e-15);
        // Cube: floor to ceiling plus four walls is the whole hemisphere.
        let cube =
            parallel_rectangles(1.0, 1.0, 1.0) + 4.0 * perpendicular_rectangles(1.0, 1.0, 1.0);
        assert!((cube - 1.0).abs() < 1e-12, "{cube}");
        // Scale-free in their arguments.
        assert!(
            (parallel_rectangles(2e6, 3e6, 1e6) - parallel_rectangles(2.0, 3.0, 1.0)).abs() < 1e-14
        );
    }

    // Point values against closed forms: the formula is exact, so only rounding remains (1e-12).
    #[test]
    fn point_values_match_closed_forms() {
        // B-3: unit square with a corner on the normal, at distance 1, facing down.
        let corner = rect(Z, DVec3::Y, DVec3::X);
        let f = point_to_polygon(DVec3::ZERO, Z, &corner);
        assert!((f - 0.1385316060).abs() < 1e-9, "{f}");
        assert!((f - element_to_corner_rectangle(1.0, 1.0, 1.0)).abs() < 1e-12);
        // Element under the centre of a 2 x 2 square at distance 1.
        let square = rect(DVec3::new(-1.0, -1.0, 1.0), 2.0 * DVec3::Y, 2.0 * DVec3::X);
        let f = point_to_polygon(DVec3::ZERO, Z, &square);
        assert!((f - 0.5541264240).abs() < 1e-9, "{f}");
        // Off-axis B-3 configurations, against the closed form.
        for &(a, b, c) in &[(0.3, 2.0, 1.0), (5.0, 0.1, 0.7), (1e3, 1e3, 1.0)] {
            let r = rect(DVec3::new(0.0, 0.0, c), b * DVec3::Y, a * DVec3::X);
            let f = point_to_polygon(DVec3::ZERO, Z, &r);
            assert!(
                (f - element_to_corner_rectangle(a, b, c)).abs() < 1e-12,
                "{a} {b} {c}: {f}"
            );
        }
    }

    // Back-facing polygons give the negated value (we return the signed value; callers clamp).
    #[test]
    fn back_facing_is_negative() {
        let square = rect(DVec3::new(-1.0, -1.0, 1.0), 2.0 * DVec3::Y, 2.0 * DVec3::X);
        let front = point_to_polygon(DVec3::ZERO, Z, &square);
        let back = point_to_polygon(DVec3::ZERO, Z, &reversed(&square));
        assert!(front > 0.0 && back < 0.0);
        assert!((front + back).abs() < 1e-15);
    }

    // A triangle passed as a quad with a repeated corner is the same triangle, bit for bit or to
    // rounding; fewer than 3 corners give 0.
    #[test]
    fn repeated_corner_triangle() {
        let tri = [
            DVec3::new(-1.0, -1.0, 1.0),
            DVec3::new(0.0, 2.0, 1.0),
            DVec3::new(2.0, 0.0, 1.0),
        ];
        let quad = [tri[0], tri[1], tri[2], tri[2]];
        let a = point_to_polygon(DVec3::ZERO, Z, &tri);
        let b = point_to_polygon(DVec3::ZERO, Z, &quad);
        assert!(a > 0.0 && (a - b).abs() < 1e-15, "{a} {b}");
        assert_eq!(point_to_polygon(DVec3::ZERO, Z, &tri[..2]), 0.0);
    }

    // Coaxial disk by an inscribed 256-gon. The polygon lies between the disk of radius
    // R cos(pi/256) and the disk of radius R, and F grows with the radius, so it must fall in
    // [F(R cos(pi/256)), F(R)], a bracket of width ~2 R^2 h^2 (pi/256)^2 / (R^2+h^2)^2 (3.8e-5
    // at R = h = 1). Also the polygon's own area-equivalent radius predicts it to ~1e-9.
    #[test]
    fn coaxial_disk_by_polygon() {
        let n = 256;
        for &(r, h) in &[(1.0, 1.0), (0.2, 3.0), (10.0, 0.5)] {
            // Clockwise seen from above: counter-clockwise from below, facing the receiver.
            let poly: Vec<DVec3> = (0..n)
                .map(|k| {
                    let phi = -2.0 * PI * k as f64 / n as f64;
                    DVec3::new(r * phi.cos(), r * phi.sin(), h)
                })
                .collect();
            let f = point_to_polygon(DVec3::ZERO, Z, &poly);
            let inner = element_to_coaxial_disk(r * (PI / n as f64).cos(), h);
            let outer = element_to_coaxial_disk(r, h);
            assert!(inner < f && f < outer, "{inner} < {f} < {outer}");
        }
    }

    // Integrated over the receiving rectangle by Gauss-Legendre against C-11 and C-14. Both
    // integrands are analytic on the closed receiver (C-14's too: F(dA -> wall) -> 1/2 smoothly at
    // the shared edge; the logs of C-14 come from the outer integral), so GL converges
    // spectrally: observed 4e-7 / 2e-12 / 1e-16 at 4 / 8 / 16 nodes for C-14 at H = W = 1, and
    // 16 nodes reach rounding for H = 0.3 .. 2. With 24 nodes, 1e-12 against the closed forms;
    // 1e-9 against the 10-digit oracles, 7e-7 against the 7-digit ones.
    #[test]
    fn integrated_matches_rectangle_closed_forms() {
        let cases_c11 = [
            (1.0, 1.0, 1.0, 0.1998248957, 1e-9),
            (2.0, 3.0, 1.0, 0.4755764, 7e-7),
        ];
        for &(a, b, c, oracle, tol) in &cases_c11 {
            // Receiver a x b on z = 0 facing up; shooter a x b at z = c facing down.
            let shooter = rect(DVec3::new(0.0, 0.0, c), b * DVec3::Y, a * DVec3::X);
            let f = rect_to_polygon(DVec3::ZERO, a * DVec3::X, b * DVec3::Y, &shooter, 24);
            eprintln!(
                "C-11 X={a} Y={b}: integrated {f:.12}, closed {:.12}",
                parallel_rectangles(a, b, c)
            );
            assert!((f - oracle).abs() < tol, "{f}");
            assert!((f - parallel_rectangles(a, b, c)).abs() < 1e-12, "{f}");
        }
        let cases_c14 = [
            (1.0, 1.0, 1.0, 0.2000437761, 1e-9),
            (1.0, 1.0, 2.0, 0.2328526, 7e-7),
        ];
        for &(l, w, h, oracle, tol) in &cases_c14 {
            // Receiver w x l on the floor (x along the shared edge, y away from it, t along y);
            // the wall h x l in y = 0, front facing +y.
            let wall = rect(DVec3::ZERO, h * DVec3::Z, l * DVec3::X);
            let f = rect_to_polygon(DVec3::ZERO, l * DVec3::X, w * DVec3::Y, &wall, 24);
            let closed = perpendicular_rectangles(l, w, h);
            eprintln!("C-14 H={h} W={w}: integrated {f:.12}, closed {closed:.12}");
            assert!((f - oracle).abs() < tol, "{f}");
            assert!((f - closed).abs() < 1e-12, "{f}");
        }
    }

    // Point form factors from inside a unit cube to its five other faces sum to 1 (the formula is
    // exact; rounding only). Also on a floor edge, where the wall above is taken at its limit.
    #[test]
    fn cube_faces_sum_to_one() {
        // Faces facing inward (front towards the cube's centre).
        let faces = [
            rect(DVec3::Z, DVec3::Y, DVec3::X),    // ceiling, front -z
            rect(DVec3::ZERO, DVec3::Z, DVec3::X), // y = 0 wall, front +y
            rect(DVec3::Y, DVec3::X, DVec3::Z),    // y = 1 wall, front -y
            rect(DVec3::ZERO, DVec3::Y, DVec3::Z), // x = 0 wall, front +x
            rect(DVec3::X, DVec3::Z, DVec3::Y),    // x = 1 wall, front -x
        ];
        let total = |x: DVec3| faces.iter().map(|f| point_to_polygon(x, Z, f)).sum::<f64>();
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for _ in 0..200 {
            let x = DVec3::new(0.5 + 0.499 * rng.unit(), 0.5 + 0.499 * rng.unit(), 0.0);
            assert!((total(x) - 1.0).abs() < 1e-12, "{x}: {}", total(x));
        }
        for x in [
            DVec3::new(0.5, 0.0, 0.0),
            DVec3::new(0.3, 1.0, 0.0),
            DVec3::new(0.0, 0.8, 0.0),
        ] {
            assert!((total(x) - 1.0).abs() < 1e-12, "edge {x}: {}", total(x));
        }
    }

    // A floor point on the shared edge under a unit wall: the exact limit 0.5 (docs/method.md, section 2.1), no NaN,
    // and continuous with points 1e-9 in front of the wall (F there is 0.5 - O(1e-9 log 1e-9)).
    #[test]
    fn receiver_on_edge_limit() {
        let wall = rect(DVec3::new(-0.5, 0.0, 0.0), DVec3::Z, DVec3::X); // front +y
        let on = point_to_polygon(DVec3::ZERO, Z, &wall);
        assert!((on - 0.5).abs() < 1e-15, "{on}");
        let near = point_to_polygon(DVec3::new(0.0, 1e-9, 0.0), Z, &wall);
        assert!((near - on).abs() < 1e-7, "{near}");
        // On the edge the receiver is in the polygon's plane, neither in front nor behind; the
        // limit is taken from the front for either winding. Just behind it is the negated value.
        let rev = reversed(&wall);
        let on_rev = point_to_polygon(DVec3::ZERO, Z, &rev);
        assert!((on_rev - 0.5).abs() < 1e-15, "{on_rev}");
        let behind = point_to_polygon(DVec3::new(0.0, 1e-9, 0.0), Z, &rev);
        assert!((behind + near).abs() < 1e-15, "{behind}");
        // Off the middle, on a diagonal (not axis-aligned) edge of a polygon leaning over the
        // receiver's side: the edge's own share is 0.5 whatever the tilt, the other edges add.
        let diag = DVec3::new(1.0, 1.0, 0.0).normalize();
        let tilted = DVec3::new(-diag.y, diag.x, 0.0) * 0.6 + Z * 0.8;
        let poly = rect(DVec3::new(0.3, 0.3, 0.0), tilted, 2.0 * diag);
        let x = DVec3::new(0.3, 0.3, 0.0) + 0.7 * diag;
        let on = point_to_polygon(x, Z, &poly);
        let near = point_to_polygon(x + 1e-9 * DVec3::new(-diag.y, diag.x, 0.0), Z, &poly);
        assert!(on > 0.5 && (near - on).abs() < 1e-7, "{on} {near}");
    }

    // A receiver at a vertex, a polygon through the receiver, below the horizon: finite; the
    // part below the plane is 0.
    #[test]
    fn degenerate_receivers_are_finite() {
        let wall = rect(DVec3::ZERO, DVec3::Z, DVec3::X);
        let f = point_to_polygon(DVec3::ZERO, Z, &wall);
        assert!(f.is_finite(), "{f}");
        let below = rect(DVec3::new(-1.0, -1.0, -1.0), 2.0 * DVec3::Y, 2.0 * DVec3::X);
        assert_eq!(point_to_polygon(DVec3::ZERO, Z, &below), 0.0);
        let below_wall = rect(DVec3::new(0.0, 1.0, -2.0), DVec3::Z, DVec3::X);
        assert_eq!(point_to_polygon(DVec3::ZERO, Z, &below_wall), 0.0);
    }

    // A big square crossing the horizon equals its hand-clipped upper part (rounding only), and
    // differs clearly from the unclipped sum.
    #[test]
    fn horizon_clipping() {
        // Wall in y = 1, z in [-1, 1], front -y (towards the receiver at the origin).
        let wall = rect(DVec3::new(-1.0, 1.0, -1.0), 2.0 * DVec3::X, 2.0 * DVec3::Z);
        let upper = rect(DVec3::new(-1.0, 1.0, 0.0), 2.0 * DVec3::X, DVec3::Z);
        let f = point_to_polygon(DVec3::ZERO, Z, &wall);
        let g = point_to_polygon(DVec3::ZERO, Z, &upper);
        assert!(g > 0.0 && (f - g).abs() < 1e-14, "{f} {g}");
        // Unclipped, the lower half cancels the upper (the sum is 0 here): the clip matters.
        let exact = |c: f64, d: f64, _: f64| c.atan2(d);
        let unclipped: f64 = -(0..4)
            .map(|i| edge_term(wall[i], wall[(i + 1) % 4], Z, Z, &exact))
            .sum::<f64>()
            / (2.0 * PI);
        eprintln!("horizon: clipped {f:.10}, unclipped {unclipped:.10}");
        assert!((unclipped - f).abs() > 1e-2);
        // A tilted triangle crossing the horizon: hand clip along the z = 0 line.
        let tri = [
            DVec3::new(0.0, 2.0, -1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(-1.0, 1.0, 1.0),
        ];
        // Edges 0-1 and 2-0 cross z = 0 at their midpoints.
        let m01 = 0.5 * (tri[0] + tri[1]);
        let m20 = 0.5 * (tri[2] + tri[0]);
        let hand = [m01, tri[1], tri[2], m20];
        let f = point_to_polygon(DVec3::ZERO, Z, &tri);
        let g = point_to_polygon(DVec3::ZERO, Z, &hand);
        assert!(f.abs() > 1e-3 && (f - g).abs() < 1e-14, "{f} {g}");
    }

    // Scale invariance 1e-6 .. 1e6, also far from the origin at scale 1: rounding only (the
    // formula is homogeneous of degree 0; each R has relative error ~1e-16, so 1e-12).
    #[test]
    fn scale_invariance() {
        let mut rng = Rng(12345);
        for _ in 0..200 {
            let x = rng.vec();
            let n = rng.vec().normalize();
            let poly: Vec<DVec3> = (0..4).map(|_| rng.vec() * 2.0).collect();
            let f = point_to_polygon(x, n, &poly);
            for s in [1e-6, 1e-3, 1e3, 1e6] {
                let fs =
                    point_to_polygon(x * s, n, &poly.iter().map(|p| *p * s).collect::<Vec<_>>());
                assert!((fs - f).abs() < 1e-12, "scale {s}: {fs} vs {f}");
            }
            let shift = DVec3::new(1e3, -2e3, 5e2);
            let ft = point_to_polygon(
                x + shift,
                n,
                &poly.iter().map(|p| *p + shift).collect::<Vec<_>>(),
            );
            assert!((ft - f).abs() < 1e-9, "shift: {ft} vs {f}");
        }
    }

    // Near contact: a receiver 1e-9 under a facing 2 x 2 square gives 1 - O(h^2) (closed form
    // 4 x B-3), and a tiny square 1e-6 under a point is the same as at scale 1.
    #[test]
    fn near_contact() {
        for h in [1e-9, 1e-6, 1e-3] {
            let square = rect(DVec3::new(-1.0, -1.0, h), 2.0 * DVec3::Y, 2.0 * DVec3::X);
            let f = point_to_polygon(DVec3::ZERO, Z, &square);
            let closed = 4.0 * element_to_corner_rectangle(1.0, 1.0, h);
            assert!(
                (f - closed).abs() < 1e-12 && (f - 1.0).abs() < 2.0 * h,
                "h {h}: {f} vs {closed}"
            );
        }
        // Grazing: a receiver 1e-9 in front of a big wall at its foot, looking along it.
        let wall = rect(DVec3::new(-1e3, 0.0, 0.0), 1e3 * DVec3::Z, 2e3 * DVec3::X);
        let f = point_to_polygon(DVec3::new(0.0, 1e-9, 0.0), Z, &wall);
        assert!((f - 0.5).abs() < 1e-6, "{f}");
    }

    // No NaN and |F| <= 1 over adversarial configurations: random quads, repeated corners,
    // receivers on edges, on vertices, on the polygon's plane, tiny and huge scales, both modes.
    #[test]
    fn no_nan_sweep() {
        let table = AcosTable::paper();
        let mut rng = Rng(0xDEAD_BEEF_CAFE_F00D);
        let mut count = 0;
        for i in 0..5000 {
            let s = [1e-6, 1e-3, 1.0, 1e3, 1e6][i % 5];
            let mut p: Vec<DVec3> = (0..4).map(|_| rng.vec() * s).collect();
            let n = rng.vec().try_normalize().unwrap_or(Z);
            let x = match (i / 5) % 8 {
                0 => rng.vec() * s,
                1 => p[0],                                            // on a vertex
                2 => p[1] + (p[2] - p[1]) * (0.5 + 0.5 * rng.unit()), // on an edge
                3 => 0.25 * (p[0] + p[1] + p[2] + p[3]),              // on the polygon's "plane"
                4 => {
                    p[3] = p[2];
                    p[0] + (p[1] - p[0]) * 0.5
                }
                5 => {
                    // planar quad, receiver in its plane on an edge, normal in the plane
                    let (u, v) = (rng.vec() * s, rng.vec() * s);
                    p = rect(DVec3::ZERO, u, v).to_vec();
                    return_edge(&p, &mut rng)
                }
                6 => {
                    p = vec![p[0]; 4];
                    p[0]
                }
                _ => p[2] + 1e-12 * s * rng.vec(),
            };
            for f in [
                point_to_polygon(x, n, &p),
                point_to_polygon_table(x, n, &p, &table),
            ] {
                assert!(
                    f.is_finite() && f.abs() <= 1.0 + 1e-9,
                    "case {i}: {f} for x {x} n {n} p {p:?}"
                );
                count += 1;
            }
        }
        assert_eq!(count, 10_000);

        fn return_edge(p: &[DVec3], rng: &mut Rng) -> DVec3 {
            p[0] + (p[1] - p[0]) * (0.5 + 0.5 * rng.unit())
        }
    }

    // The paper's table: max |error| against acos over a dense sweep of [-1, 1], per region, and
    // the form-factor error it gives on B-3, a near shooter and a far one. The bounds asserted are
    // the observed figures rounded up: interpolating sqrt-like acos near |c| = 1 over the last
    // interval of t = c^4 (width 1/2047) errs by 0.25 sqrt(1/4094) = 3.9e-3; elsewhere the
    // interpolation error is (h^2/8) max|acos''| in t plus the u16 rounding (1.2e-5).
    #[test]
    fn acos_table_error() {
        let table = AcosTable::paper();
        assert_eq!(table.entries().len(), AcosTable::LEN);
        assert_eq!(table.entries()[0], u16::MAX);
        assert_eq!(*table.entries().last().unwrap(), 0);
        assert_eq!(table.acos(1.0), 0.0);
        assert!((table.acos(-1.0) - PI).abs() < 1e-15);
        assert!((table.acos(0.0) - FRAC_PI_2).abs() < 1e-15);

        // Max |error| of a table over |c| in [lo, hi] (both signs: the fold is exact).
        let sweep = |t: &AcosTable, lo: f64, hi: f64| {
            let steps = 200_000;
            (0..=steps)
                .map(|k| lo + (hi - lo) * k as f64 / steps as f64)
                .flat_map(|c| [c, -c])
                .map(|c| (t.acos(c) - c.acos()).abs())
                .fold(0.0f64, f64::max)
        };
        let regions = [(0.0, 1.0), (0.0, 0.2), (0.2, 0.99), (0.99, 1.0)];
        let readings = [
            ("paper: |c|^4 lookup, 4th-root build", table.clone()),
            ("uniform in |c|", AcosTable::build(1, 1.0)),
            (
                "|c|^3 lookup, cube-root build",
                AcosTable::build(3, 1.0 / 3.0),
            ),
            (
                "literal: |c|^4 lookup, cube-root build",
                AcosTable::build(4, 1.0 / 3.0),
            ),
        ];
        let mut err = Vec::new();
        for (name, t) in &readings {
            let e: Vec<f64> = regions.iter().map(|&(lo, hi)| sweep(t, lo, hi)).collect();
            eprintln!("acos table {name}: max |err| rad: all {:.2e}, |c|<0.2 {:.2e}, 0.2..0.99 {:.2e}, >0.99 {:.2e}", e[0], e[1], e[2], e[3]);
            err.push(e);
        }
        // The paper's reading: the fourth power flattens t = c^4 near c = 0, so the first
        // interval spans c in [0, 2047^(-1/4)] = [0, 0.149] and interpolating pi/2 - t^(1/4) over
        // it errs by up to 0.149 * max(s^(1/4) - s) = 0.070 rad; near |c| = 1 the square root of
        // acos gives 0.25 sqrt(1 / (2 * 2047)) = 3.9e-3; in between the interpolation error falls
        // from 3.9e-4 at |c| = 0.2 (observed), plus the u16 rounding of 1.2e-5 everywhere.
        let paper = &err[0];
        assert!(
            paper[1] < 0.071 && paper[2] < 4.0e-4 && paper[3] < 3.95e-3,
            "{paper:?}"
        );
        // Better than uniform near |c| = 1 (where the paper wanted it), worse near 0.
        assert!(paper[3] < err[1][3] && paper[1] > err[1][1]);
        // The literal reading is simply wrong (acos(c^(4/3))).
        assert!(err[3][0] > 0.1);
        let literal = readings[3].1.clone();

        // Form-factor error with the table.
        let corner = rect(Z, DVec3::Y, DVec3::X);
        let exact = point_to_polygon(DVec3::ZERO, Z, &corner);
        let tab = point_to_polygon_table(DVec3::ZERO, Z, &corner, &table);
        let lit_ff = point_to_polygon_table(DVec3::ZERO, Z, &corner, &literal);
        eprintln!("  B-3: exact {exact:.10}, table {tab:.10} (abs err {:.2e}, rel {:.2e}); literal reading {lit_ff:.6}", (tab - exact).abs(), ((tab - exact) / exact).abs());
        assert!((tab - exact).abs() < 5e-6, "{tab}");
        // A small (0.02 wide) square at distance 1 over the receiver: all angles ~0.02 rad, where
        // the table is coarse.
        let small = rect(
            DVec3::new(-0.01, -0.01, 1.0),
            0.02 * DVec3::Y,
            0.02 * DVec3::X,
        );
        let exact = point_to_polygon(DVec3::ZERO, Z, &small);
        let tab = point_to_polygon_table(DVec3::ZERO, Z, &small, &table);
        let rel = ((tab - exact) / exact).abs();
        eprintln!(
            "  0.02 square at distance 1: exact {exact:.6e}, table {tab:.6e} (rel err {rel:.2e})"
        );
        assert!(rel < 0.02, "{rel}");
        // The table's worst case: a receiver at height h under the centre of a 2 x 2 square sees
        // adjacent corners at cos = h^2 / (2 + h^2); h = 0.4555 puts that at 0.094, where the
        // fourth-power mapping errs most (0.07 rad), and with |n . unit(c)| = 0.91 four such edges
        // move F by about 4 * 0.07 * 0.91 / (2 pi) = 0.04.
        let h = 0.4555;
        let square = rect(DVec3::new(-1.0, -1.0, h), 2.0 * DVec3::Y, 2.0 * DVec3::X);
        let exact = point_to_polygon(DVec3::ZERO, Z, &square);
        let tab = point_to_polygon_table(DVec3::ZERO, Z, &square, &table);
        let uni = point_to_polygon_table(DVec3::ZERO, Z, &square, &readings[1].1);
        let rel = ((tab - exact) / exact).abs();
        eprintln!("  {h} under a 2 x 2 square: exact {exact:.8}, table {tab:.8} (rel err {rel:.2e}); uniform table {uni:.8}");
        assert!(rel < 0.05, "{rel}");
    }
}
