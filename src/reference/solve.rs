//! The reference's patches, its form-factor matrix and the linear solve.
//!
//! Patches are the nodes of one fixed level on every polygon. Row `j` of the matrix holds, for
//! every shooter patch `i` that receiver `j` sees, the analytic point-to-polygon factor from
//! `j`'s midpoint rule (`k x k` sub-patch centres) to `i` and two visibility fractions from two
//! independent stratified ray sets, plus the factor times visibility of `j`'s trapezoid rule
//! (`(k + 1) x (k + 1)` points on the sub-patch corners, those on the patch's boundary inset a
//! hair) with its own rays, per set. The reference combines the two rules; their difference is
//! its quadrature error estimate (see the module doc of `reference`).
//! The solve is Gauss-Seidel on `B = E + rho * sum_i F(j->i) V(j,i) B_i`; it stops when the
//! residual power `sum_j A_j |E_j + rho_j sum_i F V B_i - B_j|` (the unshot power of a shooting
//! method standing at this `B`) is below the tolerance times the emitted power.

use super::bvh::{Bvh, Ray};
use crate::radiosity::formfactor::point_to_polygon;
use crate::radiosity::node::NodeId;
use crate::scene::{Polygon, Rgb, Scene};
use glam::DVec3;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// One receiver/shooter element: a node at the reference level.
#[derive(Clone, Debug)]
pub struct Patch {
    pub polygon: u32,
    pub node: NodeId,
    pub centre: DVec3,
    pub normal: DVec3,
    pub corners: [DVec3; 4],
    pub area: f64,
}

/// All patches of a scene at `level`, polygon by polygon, each polygon's in position order, so
/// patch `polygon * 4^level + position`.
pub fn patches(scene: &Scene, level: u8) -> Vec<Patch> {
    let side = 1u32 << level;
    let mut out = Vec::with_capacity(scene.polygons.len() * (side * side) as usize);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..side * side {
            let node = NodeId::from_position(level, pos);
            out.push(Patch {
                polygon: p as u32,
                node,
                centre: node.centre(poly),
                normal: poly.normal,
                corners: node.corners(poly),
                area: node.area(poly),
            });
        }
    }
    out
}

/// One non-zero entry of a receiver's row.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    pub shooter: u32,
    /// Unoccluded point-to-patch form factor `F(x -> A_i)` averaged over the midpoint rule's
    /// points `x` of receiver `j`, >= 0 (0 only where the trapezoid rule alone sees `i`).
    pub form_factor: f64,
    /// Visible fraction from the two independent ray sets (0 where `form_factor` is 0).
    pub visibility: [f32; 2],
    /// The trapezoid rule's form factor times visibility, one per ray set (its own rays, its
    /// own random streams).
    pub check: [f64; 2],
}

/// The form-factor matrix, row `j` = receiver `j`.
pub struct Matrix {
    pub rows: Vec<Vec<Entry>>,
    /// Pairs whose shaft no polygon can cross (visibility 1 without rays).
    pub clear_pairs: u64,
    /// Rays cast in all.
    pub rays_cast: u64,
    /// Rays per pair and set: a `k x k` jittered grid.
    pub grid: u32,
}

/// What the matrix needs besides the patches.
pub struct MatrixSettings {
    pub grid: u32,
    pub seed: u64,
    pub threads: usize,
    /// `k`: receivers are valued at `k x k` sub-patch centres (1: the centre).
    pub receiver_points: u32,
}

/// Visibility rays per set from each point of the midpoint rule (`k x k` points) and of the
/// trapezoid rule (`(k + 1) x (k + 1)`): the pair's `grid x grid` split over each rule's
/// points, at least 1, so each rule casts about `grid^2` rays per set.
pub fn point_grids(grid: u32, k: u32) -> (u32, u32) {
    ((grid / k).max(1), (grid / (k + 1)).max(1))
}

/// Rays per occludable pair, both sets and both rules.
pub fn rays_per_pair(grid: u32, k: u32) -> u32 {
    let (gv, gc) = point_grids(grid, k);
    2 * (k * k * gv * gv + (k + 1) * (k + 1) * gc * gc)
}

/// How far inside the patch the trapezoid rule's boundary points sit, as a fraction of its side:
/// off shared edges and contact lines, so a point is never exactly on another polygon.
const BOUNDARY_INSET: f64 = 1e-6;

/// splitmix64: a small, good, seedable generator; one stream per (set, receiver, shooter), so
/// the matrix does not depend on the thread count (the path tracer keys its streams alike).
pub(super) struct SplitMix(u64);

impl SplitMix {
    fn new(seed: u64, set: u64, j: u64, i: u64) -> SplitMix {
        SplitMix::from_keys(seed, &[set, j, i])
    }

    /// The stream of `seed` and `keys`.
    pub(super) fn from_keys(seed: u64, keys: &[u64]) -> SplitMix {
        let mut s = SplitMix(seed);
        for &v in keys {
            // Each input goes through the full mix, so nearby tuples give unrelated streams.
            s.0 = s.next() ^ v;
        }
        s.0 = s.next();
        s
    }

    pub(super) fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub(super) fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// `|dP/du x dP/dv|` of the bilinear map: the area density of the parameter square.
fn jacobian(c: &[DVec3; 4], u: f64, v: f64) -> f64 {
    let du = (1.0 - v) * (c[1] - c[0]) + v * (c[2] - c[3]);
    let dv = (1.0 - u) * (c[3] - c[0]) + u * (c[2] - c[1]);
    du.cross(dv).length()
}

struct Context<'a> {
    scene: &'a Scene,
    patches: &'a [Patch],
    per_polygon: usize,
    bvh: &'a Bvh,
    eps: f64,
    settings: &'a MatrixSettings,
}

/// Ray offset off surfaces: tiny against the scene's size and its coordinates' magnitude (the
/// rounding of a coordinate scales with the latter).
pub fn surface_epsilon(scene: &Scene) -> f64 {
    let (lo, hi) = scene.bounds();
    let magnitude = lo.abs().max(hi.abs()).max_element();
    1e-9 * (scene.diagonal() + magnitude)
}

/// Builds the matrix over `settings.threads` threads.
pub fn matrix(
    scene: &Scene,
    patches: &[Patch],
    level: u8,
    bvh: &Bvh,
    settings: &MatrixSettings,
) -> Matrix {
    let n = patches.len();
    let ctx = Context {
        scene,
        patches,
        per_polygon: 1usize << (2 * level),
        bvh,
        eps: surface_epsilon(scene),
        settings,
    };
    let next = AtomicUsize::new(0);
    const CHUNK: usize = 8;
    let done: Mutex<Vec<(usize, Vec<Entry>)>> = Mutex::new(Vec::with_capacity(n));
    let (clear, rays) = (AtomicUsize::new(0), AtomicUsize::new(0));
    std::thread::scope(|s| {
        for _ in 0..settings.threads.max(1) {
            s.spawn(|| {
                let mut local = Vec::new();
                let (mut local_clear, mut local_rays) = (0u64, 0u64);
                loop {
                    let start = next.fetch_add(CHUNK, Ordering::Relaxed);
                    if start >= n {
                        break;
                    }
                    for j in start..(start + CHUNK).min(n) {
                        local.push((j, ctx.row(j, &mut local_clear, &mut local_rays)));
                    }
                }
                clear.fetch_add(local_clear as usize, Ordering::Relaxed);
                rays.fetch_add(local_rays as usize, Ordering::Relaxed);
                done.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .append(&mut local);
            });
        }
    });
    let mut rows = vec![Vec::new(); n];
    for (j, row) in done.into_inner().unwrap_or_else(|e| e.into_inner()) {
        rows[j] = row;
    }
    Matrix {
        rows,
        clear_pairs: clear.into_inner() as u64,
        rays_cast: rays.into_inner() as u64,
        grid: settings.grid,
    }
}

impl Context<'_> {
    fn row(&self, j: usize, clear: &mut u64, rays: &mut u64) -> Vec<Entry> {
        let r = &self.patches[j];
        let mut row = Vec::new();
        let mut scratch = Vec::new();
        // The receiver's quadrature points: the midpoint rule's `k x k` sub-patch centres
        // (just the centre when k = 1), then the trapezoid rule's `(k + 1) x (k + 1)` sub-patch
        // corners with their weights.
        let k = self.settings.receiver_points.max(1);
        let poly = &self.scene.polygons[r.polygon as usize];
        let (u0, v0, u1, v1) = r.node.uv_rect();
        let at = |a: f64, b: f64| poly.point(u0 + (u1 - u0) * a, v0 + (v1 - v0) * b);
        let kf = f64::from(k);
        let mut points: Vec<(DVec3, f64)> = (0..k * k)
            .map(|q| {
                let (a, b) = (f64::from(q % k) + 0.5, f64::from(q / k) + 0.5);
                (at(a / kf, b / kf), 1.0 / (kf * kf))
            })
            .collect();
        let n = k + 1;
        let node = |i: u32| {
            let t = f64::from(i) / kf;
            let w = if i == 0 || i == k { 0.5 } else { 1.0 } / kf;
            (BOUNDARY_INSET + (1.0 - 2.0 * BOUNDARY_INSET) * t, w)
        };
        points.extend((0..n * n).map(|q| {
            let ((a, wa), (b, wb)) = (node(q % n), node(q / n));
            (at(a, b), wa * wb)
        }));
        let values = (k * k) as usize;
        let (grid_value, grid_check) = point_grids(self.settings.grid, k);
        for (q, shooter) in self.scene.polygons.iter().enumerate() {
            if q as u32 == r.polygon || !faces(r, shooter) {
                continue;
            }
            let base = q * self.per_polygon;
            for i in base..base + self.per_polygon {
                let s = &self.patches[i];
                // [midpoint, trapezoid]: unoccluded factor sum, factor times visibility per set.
                let (mut f_sum, mut seen) = ([0.0; 2], [[0.0f64; 2]; 2]);
                for (p, &(x, weight)) in points.iter().enumerate() {
                    let f = point_to_polygon(x, r.normal, &s.corners);
                    debug_assert!(f.is_finite(), "form factor {f} from patch {j} to patch {i}");
                    // Back-facing (negative) or below the horizon (0): no transfer; NaN is not > 0 either.
                    if f.is_nan() || f <= 0.0 {
                        continue;
                    }
                    let (which, grid) = if p < values {
                        (0, grid_value)
                    } else {
                        (1, grid_check)
                    };
                    let stream = (j * points.len() + p) as u64;
                    let v = self.visibility(x, stream, j, i, grid, &mut scratch, clear, rays);
                    let f = weight * f;
                    f_sum[which] += f;
                    seen[which][0] += f * f64::from(v[0]);
                    seen[which][1] += f * f64::from(v[1]);
                }
                if f_sum[0] <= 0.0 && f_sum[1] <= 0.0 {
                    continue;
                }
                let fraction = |x: f64| {
                    if f_sum[0] > 0.0 {
                        (x / f_sum[0]) as f32
                    } else {
                        0.0
                    }
                };
                // Mean form factor over the points, visibility weighted by each point's share.
                row.push(Entry {
                    shooter: i as u32,
                    form_factor: f_sum[0],
                    visibility: [fraction(seen[0][0]), fraction(seen[0][1])],
                    check: seen[1],
                });
            }
        }
        row
    }

    /// The two visible fractions of shooter patch `i` seen from point `x` of receiver patch
    /// `j` (its centre, or a quadrature point), with a `grid x grid` ray set each; `stream`
    /// names the point's random stream (the receiver index when `x` is its centre).
    #[allow(clippy::too_many_arguments)]
    fn visibility(
        &self,
        x: DVec3,
        stream: u64,
        j: usize,
        i: usize,
        grid: u32,
        candidates: &mut Vec<u32>,
        clear: &mut u64,
        rays: &mut u64,
    ) -> [f32; 2] {
        let (r, s) = (&self.patches[j], &self.patches[i]);
        let origin = x + self.eps * r.normal;
        let lift = self.eps * s.normal;
        let hull = [
            origin,
            s.corners[0] + lift,
            s.corners[1] + lift,
            s.corners[2] + lift,
            s.corners[3] + lift,
        ];
        let skip = [r.polygon, s.polygon];
        candidates.clear();
        self.bvh
            .hull_candidates(&hull, 1e-3 * self.eps, skip, candidates);
        if candidates.is_empty() {
            *clear += 1;
            return [1.0, 1.0];
        }
        // Few candidates (the usual case): test them directly; many: the full traversal.
        let direct = candidates.len() <= 16;
        let poly = &self.scene.polygons[s.polygon as usize];
        let (u0, v0, u1, v1) = s.node.uv_rect();
        let k = grid;
        let step = 1.0 / f64::from(k);
        let mut out = [0.0f32; 2];
        for (set, o) in out.iter_mut().enumerate() {
            let mut rng = SplitMix::new(self.settings.seed, set as u64, stream, i as u64);
            let (mut seen, mut total, mut seen_n) = (0.0, 0.0, 0u32);
            for a in 0..k {
                for b in 0..k {
                    let u = u0 + (u1 - u0) * (f64::from(a) + rng.unit()) * step;
                    let v = v0 + (v1 - v0) * (f64::from(b) + rng.unit()) * step;
                    let target = poly.point(u, v) + lift;
                    let d = target - origin;
                    // Weight each sample by the point-to-area kernel: the fraction is then that
                    // of the form factor, not of the area.
                    let r2 = d.length_squared();
                    let w = jacobian(&poly.corners, u, v)
                        * r.normal.dot(d).max(0.0)
                        * (-s.normal.dot(d)).max(0.0)
                        / (r2 * r2);
                    let ray = Ray::new(origin, d);
                    let visible = !if direct {
                        self.bvh.occluded_among(&ray, 1e-9, 1.0 - 1e-9, candidates)
                    } else {
                        self.bvh.occluded(&ray, 1e-9, 1.0 - 1e-9, skip)
                    };
                    *rays += 1;
                    total += w;
                    if visible {
                        seen += w;
                        seen_n += 1;
                    }
                }
            }
            *o = if total > 0.0 {
                (seen / total) as f32
            } else {
                seen_n as f32 / (k * k) as f32
            };
        }
        out
    }
}

/// Cheap polygon-level cull: some corner of `shooter` above the receiver's plane and the
/// receiver's centre in front of the shooter's plane.
fn faces(r: &Patch, shooter: &Polygon) -> bool {
    let above = shooter
        .corners
        .iter()
        .any(|c| r.normal.dot(*c - r.centre) > 0.0);
    above && shooter.normal.dot(r.centre - shooter.corners[0]) > 0.0
}

/// Result of one linear solve.
pub struct Solution {
    pub radiosity: Vec<Rgb>,
    pub sweeps: u32,
    /// Final residual power over emitted power (all channels summed).
    pub residual_ratio: f64,
}

/// Solves `B = E + rho * sum F V B` by Gauss-Seidel, `F V` of an entry given by `factor`, from
/// `initial`.
/// Err carries the residual ratio reached when `max_sweeps` ran out.
pub fn gauss_seidel(
    scene: &Scene,
    patches: &[Patch],
    matrix: &Matrix,
    factor: impl Fn(&Entry) -> f64,
    initial: Vec<Rgb>,
    tolerance: f64,
    max_sweeps: u32,
) -> std::result::Result<Solution, (f64, u32)> {
    let n = patches.len();
    let emitted: f64 = scene.emitted_power().iter().sum();
    let mut b = initial;
    let (emission, reflectance): (Vec<Rgb>, Vec<Rgb>) = patches
        .iter()
        .map(|p| {
            let poly = &scene.polygons[p.polygon as usize];
            (poly.emission, poly.reflectance)
        })
        .unzip();
    if emitted <= 0.0 {
        return Ok(Solution {
            radiosity: vec![[0.0; 3]; n],
            sweeps: 0,
            residual_ratio: 0.0,
        });
    }
    let gather = |b: &[Rgb], j: usize| {
        let mut s = [0.0; 3];
        for e in &matrix.rows[j] {
            let f = factor(e);
            let bi = &b[e.shooter as usize];
            for k in 0..3 {
                s[k] += f * bi[k];
            }
        }
        let mut out = emission[j];
        for k in 0..3 {
            out[k] += reflectance[j][k] * s[k];
        }
        out
    };
    let residual = |b: &[Rgb]| {
        let mut power = 0.0;
        for j in 0..n {
            let g = gather(b, j);
            power += patches[j].area * (0..3).map(|k| (g[k] - b[j][k]).abs()).sum::<f64>();
        }
        power / emitted
    };
    let mut sweeps = 0;
    loop {
        let mut change = 0.0;
        for j in 0..n {
            let g = gather(&b, j);
            change += patches[j].area * (0..3).map(|k| (g[k] - b[j][k]).abs()).sum::<f64>();
            b[j] = g;
        }
        sweeps += 1;
        // The sweep's change is the residual met along the way: a cheap proxy; confirm with the
        // true residual before stopping.
        if change / emitted <= tolerance {
            let r = residual(&b);
            if r <= tolerance {
                return Ok(Solution {
                    radiosity: b,
                    sweeps,
                    residual_ratio: r,
                });
            }
        }
        if sweeps >= max_sweeps {
            return Err((residual(&b), sweeps));
        }
    }
}
