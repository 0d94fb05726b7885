//! The independent CPU reference solver in `f64`, used to measure the error of the GPU
//! variants. It shares with the GPU path only scene loading and node indexing (and the `f64`
//! analytic form factor, the shader's twin).
//!
//! - **Patches**: every polygon uniformly subdivided to one fixed `level`; the patches are the
//!   [`NodeId`]s of that level.
//! - **Form factors**: `F(j -> i)` from receiver patch `j` to shooter patch `i` is the analytic
//!   point-to-polygon factor at points of `j` times a visible fraction from rays cast against
//!   every polygon of the scene (a BVH, `bvh.rs`), averaged over `j` by two rules of
//!   `k = receiver_points`: the midpoint rule `M` (the centres of `k x k` sub-patches) and the
//!   trapezoid rule `T` (their `(k + 1) x (k + 1)` corners, those on the patch's boundary inset
//!   by 1e-6 of its side), each point with its own rays. The reference uses `S = (2 M + T) / 3`,
//!   which cancels both rules' `h^2` error terms where the kernel is smooth (the error falls
//!   16x per level) and errs by `1/sqrt(3)` of `M` alone across an edge (see below). The
//!   rays run from the point, lifted off its surface by a tiny epsilon, to jittered stratified
//!   points on `i`; each ray counts with the point-to-area kernel at its sample, so the fraction
//!   is one of form factor, not of area. Pairs whose shaft no other polygon can cross take
//!   visibility 1 without rays.
//! - **Solve**: Gauss-Seidel on `B = E + rho * sum_i F(j->i) B_i` until the residual power (the
//!   unshot power of a shooting method at that `B`) is below `tolerance` times the emitted
//!   power.
//! - **Own error** ([`Reference::own_error`], area-weighted RMS relative as [`compare`]
//!   measures, over all patches and over the lit ones), two parts:
//!   - *visibility*: two independent ray sets of `rays/2` each give solutions `B_a`, `B_b`; the
//!     reference is the solve with their mean, and the part is `|B_a - B_b| / 2` (the RMS of
//!     `B_a` against the reference), the expected Monte Carlo error of the mean of two
//!     independent estimates.
//!   - *quadrature*: where a patch straddles a contact line (a block standing on a floor that
//!     is one polygon) or a shadow edge, its points decide strips of it: the error is `O(h / k)`
//!     there, tens of percent of the patch's value. The solves with `M` and with `T` alone
//!     differ by `D` per patch; per set, `D` also holds both rules' ray noise, which the
//!     product `D_a D_b` of the two independent sets removes (in the mean). The part is
//!     `sqrt(mean of D_a D_b)` times [`QUADRATURE_SCALE`] = 1/3, the RMS ratio of the error of
//!     `S` to `D` for an edge at a random offset (an upper bound where the radiosity is smooth).
//!   - the *total*, `sqrt(visibility^2 + quadrature^2)`, is [`Reference::error_estimate`].
//!     `total_error_estimate_is_honest_at_contacts_and_shadow_edges` checks it against a
//!     16 x 16-point reference: actual / estimate 0.39 to 1.12.
//!
//!   The cost: both rules' rays, about twice the rays of the midpoint rule alone, and seven
//!   solves (`S_a`, `S_b`, their mean, `M_a`, `T_a`, `M_b`, `T_b`; all but the first start next
//!   to their solution).
//!
//! Results are deterministic: each (set, receiver point, shooter patch) has its own random
//! stream, independent of the thread count.
//!
//! Measured accuracy (the tests): parallel unit squares at gap 1 (C-11) are off by 8.6e-5,
//! 5.3e-6, 3.3e-7 at levels 2, 3, 4 with 1 x 1 points (h^4; Richardson 5e-10; the midpoint rule
//! alone gave 9.6e-3, 2.4e-3, 5.9e-4); perpendicular ones (C-14) by -2.1e-5, -1.3e-6, -8.3e-8.
//! A closed cube with uniform `E` gives `E / (1 - rho)` to the solve tolerance (point factors
//! from inside sum to 1 to 1e-15). Point factors are not exactly reciprocal; the power balance
//! of a closed 3 x 0.5 x 1 box shows it, falling with the level. On the shipped scenes at the
//! bench's settings the quadrature part dominates by far (docs/method.md, section 2.4).

mod bvh;
pub mod path;
mod solve;
#[cfg(test)]
mod tests;

use crate::error::{Error, Result, Setting};
use crate::radiosity::node::{NodeId, MAX_LEVEL};
use crate::scene::{Rgb, Scene};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Most patches a reference may have: the matrix is dense-ish, `patches^2` pairs.
pub const MAX_PATCHES: usize = 12_000;

/// Bump when the reference's method changes, so old cache files are recomputed (4: the path
/// tracer's emission by multiple importance sampling).
const FORMAT: u32 = 4;

/// How the reference is computed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceSettings {
    /// Uniform subdivision level of every polygon (`4^level` patches each).
    pub level: u8,
    /// Visibility rays per patch pair and receiver rule, in two independent sets of jittered
    /// `g x g` grids with `g = max(1, round(sqrt(rays / 2)))`, split over the rule's points
    /// (`g / points per side` per side, at least 1); [`ReferenceStats::rays_per_pair`] is the
    /// count actually cast.
    pub rays: u32,
    /// Stop when the residual (unshot) power is below this fraction of the emitted power.
    pub tolerance: f64,
    /// Seed of the jitter.
    pub seed: u64,
    /// Receiver quadrature `k`: each receiver patch is valued by the midpoint rule over the
    /// centres of a `k x k` grid of sub-patches and the trapezoid rule over their `(k + 1) x
    /// (k + 1)` corners (each point with its own form factor and visibility), combined as
    /// `(2 M + T) / 3`, so a patch's value is its mean rather than its centre's; the rules'
    /// difference is the quadrature error estimate (see the module doc). 1 = the centre and
    /// the four corners. The rays per point are the pair's rays divided by the rule's points
    /// (at least one per set), so the cost stays near twice that of the centre alone.
    #[serde(default = "one")]
    pub receiver_points: u32,
    /// Path-traced reference: 0 for the patch solve above; `N > 0` values every patch by
    /// the mean of `N` Monte Carlo paths from points uniform over it instead ([`path`]), with
    /// no discretisation error (`rays`, `tolerance` and `receiver_points` do not apply).
    #[serde(default)]
    pub paths: u32,
    /// Path-traced: once `paths` are traced, more (in further independent rounds, up to
    /// [`path::MAX_PATH_SCALE`] times `paths` in all) while the RMS noise over the lit patches
    /// is above this (0: `paths` only).
    #[serde(default)]
    pub noise: f64,
    /// Worker threads for the form factors; 0 = all cores. Not part of the cache key: the
    /// result does not depend on it.
    pub threads: usize,
}

fn one() -> u32 {
    1
}

impl Default for ReferenceSettings {
    fn default() -> Self {
        ReferenceSettings {
            level: 3,
            rays: 32,
            tolerance: 1e-6,
            seed: 1,
            receiver_points: 1,
            paths: 0,
            noise: 0.0,
            threads: 0,
        }
    }
}

impl ReferenceSettings {
    /// What the reference is, in a few words: its level and method.
    pub fn describe(&self) -> String {
        if self.paths > 0 && self.noise > 0.0 {
            format!(
                "level {}, path-traced with {} paths per patch or more, to a lit noise of at most {} %",
                self.level,
                self.paths,
                self.noise * 100.0
            )
        } else if self.paths > 0 {
            format!(
                "level {}, path-traced with {} paths per patch",
                self.level, self.paths
            )
        } else {
            format!(
                "level {}, patch solve with {} rays and {k} x {k} receiver points",
                self.level,
                self.rays,
                k = self.receiver_points.max(1)
            )
        }
    }

    /// Side of each of the two jittered grids.
    pub fn grid(&self) -> u32 {
        ((f64::from(self.rays) / 2.0).sqrt().round() as u32).max(1)
    }
}

/// What the reference cost and how well it converged.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferenceStats {
    pub patches: usize,
    /// Non-zero form factors (receiver, shooter) pairs.
    pub pairs: u64,
    /// Pairs found unoccludable without rays.
    pub clear_pairs: u64,
    pub rays_cast: u64,
    /// Rays per occludable pair, both sets, both receiver rules.
    pub rays_per_pair: u32,
    /// Gauss-Seidel sweeps of the solve from `E` (the first ray set's; the other two solves
    /// start next to their solution and take a few).
    pub sweeps: u32,
    /// Final residual power / emitted power.
    pub residual_ratio: f64,
    /// Largest `sum_i F(j->i) V(j,i)` over receivers: about 1 in a closed scene, a check on the
    /// form factors.
    pub max_form_factor_sum: f64,
    pub form_factor_time_s: f64,
    pub solve_time_s: f64,
    pub threads: usize,
}

/// A reference solution: the radiosity of every patch at one level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub level: u8,
    /// `[polygon][position]`, position `y * 2^level + x` ([`NodeId::position`]).
    pub radiosity: Vec<Vec<Rgb>>,
    /// The total own error estimate over all patches, `own_error.all.total` (see the module
    /// doc): area-weighted RMS relative error, as [`compare`] measures it.
    pub error_estimate: f64,
    /// The own error estimate in parts (visibility, quadrature, total), over all patches and
    /// over the lit ones.
    pub own_error: OwnError,
    pub settings: ReferenceSettings,
    pub stats: ReferenceStats,
}

/// One own error estimate, area-weighted RMS of the channel-averaged relative error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorParts {
    /// Monte Carlo visibility: `|B_a - B_b| / 2` of the two ray sets.
    pub visibility: f64,
    /// Receiver quadrature: the trapezoid rule against the midpoint rule, its noise removed, scaled
    /// by [`QUADRATURE_SCALE`].
    pub quadrature: f64,
    /// `sqrt(visibility^2 + quadrature^2)`.
    pub total: f64,
}

/// The reference's own error estimate over all patches and over the lit ones.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OwnError {
    /// Over every patch, as [`compare`] measures.
    pub all: ErrorParts,
    /// Over the patches whose reference radiosity is at least [`LIT_FRACTION`] of the scene's
    /// area-weighted mean (channels averaged), as the bench's lit measure.
    pub lit: ErrorParts,
}

/// A patch is *lit* when its channel-averaged radiosity is at least this fraction of the
/// scene's area-weighted mean (the bench's lit measure uses the same).
pub const LIT_FRACTION: f64 = 1e-2;

/// The factor from the RMS difference of the trapezoid and midpoint rules, `D = T - M`, to the
/// RMS error of the combined rule `S = (2 M + T) / 3`, where the error comes from edges (a
/// contact line or a shadow edge across the patch). Along the edge's normal each rule's error
/// is a sawtooth of the edge's offset (a point decides a strip of width `h / k` around it), of
/// the same RMS `sigma` for both, the trapezoid's shifted by half a period against the
/// midpoint's: correlation -1/2. Then `RMS(D) = sqrt(3) sigma` and `RMS(S) = sigma / sqrt(3)`,
/// a factor 1/3. Where the radiosity is smooth `S` cancels the `h^2` terms of both rules
/// (`T` errs by -2 times `M`): the estimate is then an upper bound.
pub const QUADRATURE_SCALE: f64 = 1.0 / 3.0;

impl Reference {
    /// The radiosity of `node` of `polygon` for `node.level <= self.level`: the area-weighted
    /// mean of its leaves.
    pub fn radiosity_at(&self, scene: &Scene, polygon: usize, node: NodeId) -> Rgb {
        assert!(
            node.level <= self.level,
            "node level {} finer than the reference's {}",
            node.level,
            self.level
        );
        let poly = &scene.polygons[polygon];
        let s = self.level - node.level;
        let (mut sum, mut area) = ([0.0; 3], 0.0);
        for dy in 0..1u32 << s {
            for dx in 0..1u32 << s {
                let leaf = NodeId::new(self.level, (node.x << s) + dx, (node.y << s) + dy);
                let a = leaf.area(poly);
                let b = self.radiosity[polygon][leaf.position() as usize];
                for k in 0..3 {
                    sum[k] += a * b[k];
                }
                area += a;
            }
        }
        if area > 0.0 {
            sum.map(|v| v / area)
        } else {
            self.radiosity[polygon]
                [NodeId::new(self.level, node.x << s, node.y << s).position() as usize]
        }
    }
}

/// The error of a solution against a reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Area-weighted RMS over the reference's leaves of the channel-averaged relative error.
    pub rms_rel_error: f64,
    /// Largest channel-averaged relative error of a leaf.
    pub max_rel_error: f64,
    /// The object whose area-weighted mean radiosity is worst, and that mean's relative error.
    pub worst_object: (String, f64),
    /// The denominator floor used where the reference is (nearly) 0: `1e-6` times the
    /// reference's area-weighted mean radiosity over the scene and the channels.
    pub floor: f64,
}

/// The floor of the relative error's denominator, as a fraction of the scene's mean radiosity.
pub const FLOOR_FRACTION: f64 = 1e-6;

/// The channel-averaged signed relative difference `(x - y) / max(reference, floor)`.
fn signed_relative(x: Rgb, y: Rgb, reference: Rgb, floor: f64) -> f64 {
    (0..3)
        .map(|k| (x[k] - y[k]) / reference[k].max(floor))
        .sum::<f64>()
        / 3.0
}

fn relative(sol: Rgb, reference: Rgb, floor: f64) -> f64 {
    let e = (0..3)
        .map(|k| (sol[k] - reference[k]).abs() / reference[k].max(floor))
        .sum::<f64>()
        / 3.0;
    // A non-finite solution is infinitely wrong, not silently dropped by max().
    if e.is_finite() {
        e
    } else {
        f64::INFINITY
    }
}

/// Compares a solution with the reference. `solution(polygon, node)` gives the solved radiosity
/// of a node at the reference's level (the caller pulls or pushes its hierarchy to that level).
///
/// Relative error of a leaf: `|B_sol - B_ref| / max(B_ref, floor)` per channel, averaged over
/// the three channels, `floor = 1e-6 *` the reference's area-weighted mean radiosity (so leaves
/// and channels the reference leaves dark still count a solution's light there, heavily, and a
/// solution that is also dark there counts 0). A non-finite solution value counts as infinite
/// error. Leaves include emitters.
pub fn compare(
    scene: &Scene,
    reference: &Reference,
    solution: impl Fn(usize, NodeId) -> Rgb,
) -> ErrorStats {
    assert_eq!(
        reference.radiosity.len(),
        scene.polygons.len(),
        "reference of {} polygons compared on a scene of {}",
        reference.radiosity.len(),
        scene.polygons.len()
    );
    let level = reference.level;
    let count = 1u32 << (2 * level);
    let (mut total_area, mut mean) = (0.0, 0.0);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let a = NodeId::from_position(level, pos).area(poly);
            let b = reference.radiosity[p][pos as usize];
            total_area += a;
            mean += a * (b[0] + b[1] + b[2]) / 3.0;
        }
    }
    let (floor, _) = floor_and_lit_threshold(total_area, mean);
    let objects = scene.object_count();
    let mut per_object = vec![([0.0; 3], [0.0; 3], 0.0); objects];
    let (mut sq, mut max) = (0.0, 0.0f64);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let node = NodeId::from_position(level, pos);
            let a = node.area(poly);
            let r = reference.radiosity[p][pos as usize];
            let s = solution(p, node);
            let e = relative(s, r, floor);
            sq += a * e * e;
            max = max.max(e);
            let o = &mut per_object[poly.object];
            for k in 0..3 {
                o.0[k] += a * s[k];
                o.1[k] += a * r[k];
            }
            o.2 += a;
        }
    }
    let mut worst = (String::new(), 0.0);
    for (i, (s, r, a)) in per_object.iter().enumerate() {
        if *a <= 0.0 {
            continue;
        }
        let e = relative(s.map(|v| v / a), r.map(|v| v / a), floor);
        if worst.0.is_empty() || e > worst.1 {
            let name = scene
                .objects
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("object {i}"));
            worst = (name, e);
        }
    }
    ErrorStats {
        rms_rel_error: if total_area > 0.0 {
            (sq / total_area).sqrt()
        } else {
            0.0
        },
        max_rel_error: max,
        worst_object: worst,
        floor,
    }
}

/// Computes the reference solution.
pub fn solve(scene: &Scene, s: &ReferenceSettings) -> Result<Reference> {
    validate(scene, s)?;
    let threads = if s.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        s.threads
    };
    if s.paths > 0 {
        return Ok(path::patch_reference(scene, s, threads));
    }
    let t0 = Instant::now();
    let patches = solve::patches(scene, s.level);
    let bvh = bvh::Bvh::new(&scene.polygons);
    let grid = s.grid();
    let matrix = solve::matrix(
        scene,
        &patches,
        s.level,
        &bvh,
        &solve::MatrixSettings {
            grid,
            seed: s.seed,
            threads,
            receiver_points: s.receiver_points.max(1),
        },
    );
    let form_factor_time_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let rho_max = scene
        .polygons
        .iter()
        .flat_map(|p| p.reflectance)
        .fold(0.0f64, f64::max);
    // Gauss-Seidel contracts at least as fast as Jacobi, whose rate is at most rho_max.
    let max_sweeps = if rho_max < 1.0 && rho_max > 0.0 {
        (4.0 * s.tolerance.ln() / rho_max.ln()).min(1e7) as u32 + 100
    } else {
        1_000_000
    };
    // The factor times visibility each solve uses, with `M_s` the midpoint rule and `T_s` the
    // trapezoid rule of ray set `s`: 0, 1 `S_s = (2 M_s + T_s) / 3` of set a, b; 2 their mean
    // (the reference); 3, 4 `M_a`, `T_a`; 5, 6 `M_b`, `T_b`.
    let midpoint = |e: &solve::Entry, set: usize| e.form_factor * f64::from(e.visibility[set]);
    let combined = |e: &solve::Entry, set: usize| (2.0 * midpoint(e, set) + e.check[set]) / 3.0;
    let run = |which: usize, initial: Vec<Rgb>| {
        solve::gauss_seidel(
            scene,
            &patches,
            &matrix,
            |e| match which {
                0 | 1 => combined(e, which),
                3 => midpoint(e, 0),
                4 => e.check[0],
                5 => midpoint(e, 1),
                6 => e.check[1],
                _ => 0.5 * (combined(e, 0) + combined(e, 1)),
            },
            initial,
            s.tolerance,
            max_sweeps,
        )
        .map_err(|(ratio, sweeps)| {
            Error::setting(
                Setting::ReferenceTolerance,
                format!(
                    "residual power {ratio:.3e} of emitted after {sweeps} sweeps, above {:.1e} \
                     (reflectance up to {rho_max} converges too slowly)",
                    s.tolerance
                ),
            )
        })
    };
    let emission: Vec<Rgb> = patches
        .iter()
        .map(|p| scene.polygons[p.polygon as usize].emission)
        .collect();
    let a = run(0, emission)?;
    let b = run(1, a.radiosity.clone())?;
    let start: Vec<Rgb> = a
        .radiosity
        .iter()
        .zip(&b.radiosity)
        .map(|(x, y)| {
            [
                0.5 * (x[0] + y[0]),
                0.5 * (x[1] + y[1]),
                0.5 * (x[2] + y[2]),
            ]
        })
        .collect();
    let mean = run(2, start)?;
    let [mid_a, trap_a] = [3, 4].map(|w| run(w, a.radiosity.clone()));
    let [mid_b, trap_b] = [5, 6].map(|w| run(w, b.radiosity.clone()));
    let (mid_a, trap_a, mid_b, trap_b) = (mid_a?, trap_a?, mid_b?, trap_b?);
    let solve_time_s = t1.elapsed().as_secs_f64();

    let per_polygon = 1usize << (2 * s.level);
    let split = |v: &[Rgb]| {
        v.chunks(per_polygon)
            .map(|c| c.to_vec())
            .collect::<Vec<_>>()
    };
    let max_form_factor_sum = matrix
        .rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|e| 0.5 * (combined(e, 0) + combined(e, 1)))
                .sum::<f64>()
        })
        .fold(0.0, f64::max);
    let k = s.receiver_points.max(1);
    let own_error = own_error(
        &patches,
        [
            &mean.radiosity,
            &a.radiosity,
            &mid_a.radiosity,
            &trap_a.radiosity,
            &mid_b.radiosity,
            &trap_b.radiosity,
        ],
    );
    Ok(Reference {
        level: s.level,
        radiosity: split(&mean.radiosity),
        error_estimate: own_error.all.total,
        own_error,
        settings: s.clone(),
        stats: ReferenceStats {
            patches: patches.len(),
            pairs: matrix.rows.iter().map(|r| r.len() as u64).sum(),
            clear_pairs: matrix.clear_pairs,
            rays_cast: matrix.rays_cast,
            rays_per_pair: solve::rays_per_pair(matrix.grid, k),
            sweeps: a.sweeps,
            residual_ratio: mean.residual_ratio,
            max_form_factor_sum,
            form_factor_time_s,
            solve_time_s,
            threads,
        },
    })
}

/// The relative errors' floor ([`compare`]) and the lit threshold ([`LIT_FRACTION`]) of a
/// reference whose patches cover `area` with `weighted` the area-weighted sum of their
/// channel-averaged radiosity.
fn floor_and_lit_threshold(area: f64, weighted: f64) -> (f64, f64) {
    if area > 0.0 && weighted > 0.0 {
        (
            FLOOR_FRACTION * weighted / area,
            LIT_FRACTION * weighted / area,
        )
    } else {
        (f64::MIN_POSITIVE, 0.0)
    }
}

/// The own error estimate from the solves `[mean, a, M_a, T_a, M_b, T_b]` (per patch, in patch
/// order): the reference, the combined rule with ray set a, and the midpoint and trapezoid
/// rules with each set.
///
/// - Visibility, per patch: the relative error of `B_a` against the mean ([`compare`]'s
///   measure), i.e. `|B_a - B_b| / 2`.
/// - Quadrature, per patch: `D_s = (B(T_s) - B(M_s)) / B` (channel-averaged, signed) for each
///   set `s` is the rules' difference plus both rules' ray noise; the sets' noises are
///   independent, so `D_a D_b` estimates the squared difference without the noise (unbiased,
///   though one patch's may be negative). Its area-weighted mean, clamped at 0, square-rooted
///   and times [`QUADRATURE_SCALE`], is the quadrature part.
///
/// The relative errors' floor is [`compare`]'s; lit patches as [`OwnError::lit`].
fn own_error(patches: &[solve::Patch], b: [&[Rgb]; 6]) -> OwnError {
    let [mean, a, mid_a, trap_a, mid_b, trap_b] = b;
    let mean3 = |b: Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let area: f64 = patches.iter().map(|p| p.area).sum();
    let weighted: f64 = patches
        .iter()
        .zip(mean)
        .map(|(p, b)| p.area * mean3(*b))
        .sum();
    let (floor, threshold) = floor_and_lit_threshold(area, weighted);
    // [all, lit]: area, sum A e_vis^2, sum A D_a D_b.
    let mut sums = [[0.0f64; 3]; 2];
    for (j, p) in patches.iter().enumerate() {
        let r = mean[j];
        let vis = relative(a[j], r, floor);
        let da = signed_relative(trap_a[j], mid_a[j], r, floor);
        let db = signed_relative(trap_b[j], mid_b[j], r, floor);
        let lit = mean3(r) >= threshold;
        for (which, s) in sums.iter_mut().enumerate() {
            if which == 1 && !lit {
                continue;
            }
            s[0] += p.area;
            s[1] += p.area * vis * vis;
            s[2] += p.area * da * db;
        }
    }
    let parts = |[area, vis, quad]: [f64; 3]| {
        if area <= 0.0 {
            return ErrorParts::default();
        }
        let visibility = (vis / area).sqrt();
        let quadrature = QUADRATURE_SCALE * (quad / area).max(0.0).sqrt();
        ErrorParts {
            visibility,
            quadrature,
            total: visibility.hypot(quadrature),
        }
    };
    OwnError {
        all: parts(sums[0]),
        lit: parts(sums[1]),
    }
}

fn validate(scene: &Scene, s: &ReferenceSettings) -> Result<()> {
    if s.level > MAX_LEVEL {
        return Err(Error::setting(
            Setting::ReferenceLevel,
            format!("{} is above {MAX_LEVEL}", s.level),
        ));
    }
    let patches = scene.polygons.len().saturating_mul(1usize << (2 * s.level));
    if patches > MAX_PATCHES {
        return Err(Error::setting(
            Setting::ReferenceLevel,
            format!(
                "{} polygons at level {} make {patches} patches, above {MAX_PATCHES} (the matrix has patches^2 pairs); lower the level",
                scene.polygons.len(),
                s.level
            ),
        ));
    }
    if s.paths == 1 {
        return Err(Error::setting(
            Setting::ReferencePaths,
            "1 path per patch gives no noise estimate: 0 (the patch solve) or at least 2",
        ));
    }
    if !(s.noise.is_finite() && (0.0..1.0).contains(&s.noise)) {
        return Err(Error::setting(
            Setting::ReferenceNoise,
            format!("{} is not in [0, 1) (0: the paths given only)", s.noise),
        ));
    }
    if s.rays < 2 {
        return Err(Error::setting(
            Setting::ReferenceRays,
            format!("{} is below 2 (two ray sets)", s.rays),
        ));
    }
    if !(s.tolerance > 0.0 && s.tolerance < 1.0) {
        return Err(Error::setting(
            Setting::ReferenceTolerance,
            format!("{} is not in (0, 1)", s.tolerance),
        ));
    }
    Ok(())
}

/// FNV-1a, 64 bits.
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
}

/// The cache key: the scene's polygon data (corners, sides, reflectance, emission, bit for
/// bit) and the settings that shape the result (not `threads`), plus the method's version.
pub fn cache_key(scene: &Scene, s: &ReferenceSettings) -> u64 {
    let mut h = Fnv::new();
    h.bytes(b"miprad-reference");
    h.u64(u64::from(FORMAT));
    h.u64(u64::from(s.level));
    h.u64(u64::from(s.rays));
    h.f64(s.tolerance);
    h.u64(s.seed);
    if s.receiver_points != 1 {
        h.u64(u64::from(s.receiver_points));
    }
    if s.paths != 0 {
        h.bytes(b"paths");
        h.u64(u64::from(s.paths));
        if s.noise != 0.0 {
            h.bytes(b"noise");
            h.f64(s.noise);
        }
    }
    h.u64(scene.polygons.len() as u64);
    for p in &scene.polygons {
        for c in &p.corners {
            for v in c.to_array() {
                h.f64(v);
            }
        }
        h.u64(u64::from(p.sides));
        for v in p.reflectance.iter().chain(&p.emission) {
            h.f64(*v);
        }
    }
    h.0
}

/// The cache file of a scene and settings in `dir`.
pub fn cache_path(scene: &Scene, s: &ReferenceSettings, dir: &Path) -> PathBuf {
    dir.join(format!("reference-{:016x}.json", cache_key(scene, s)))
}

#[derive(Serialize, Deserialize)]
struct CacheFile {
    format: u32,
    key: String,
    reference: Reference,
}

/// [`solve()`], cached in `dir/reference-<key>.json` (see [`cache_key`]). A missing, unreadable,
/// corrupt or mismatching cache file is recomputed and rewritten, not an error; the write is
/// atomic (a temporary file renamed over the target).
pub fn solve_cached(scene: &Scene, s: &ReferenceSettings, dir: &Path) -> Result<Reference> {
    let key = format!("{:016x}", cache_key(scene, s));
    let path = cache_path(scene, s, dir);
    if let Some(r) = load(&path, &key, scene, s) {
        return Ok(r);
    }
    let reference = solve(scene, s)?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let file = CacheFile {
        format: FORMAT,
        key,
        reference,
    };
    let text = serde_json::to_string(&file).map_err(|e| Error::Output {
        path: path.clone(),
        msg: e.to_string(),
    })?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let tmp = path.with_extension(format!("json.tmp-{}-{nanos}", std::process::id()));
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    if let Err(e) = std::fs::rename(&tmp, &path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&path)(e));
    }
    Ok(file.reference)
}

fn load(path: &Path, key: &str, scene: &Scene, s: &ReferenceSettings) -> Option<Reference> {
    let text = std::fs::read_to_string(path).ok()?;
    let file: CacheFile = serde_json::from_str(&text).ok()?;
    let r = file.reference;
    let per_polygon = 1usize << (2 * s.level);
    let fits = file.format == FORMAT
        && file.key == key
        && r.level == s.level
        && r.settings.rays == s.rays
        && r.settings.seed == s.seed
        && r.settings.paths == s.paths
        && r.settings.tolerance.to_bits() == s.tolerance.to_bits()
        && r.radiosity.len() == scene.polygons.len()
        && r.radiosity
            .iter()
            .all(|p| p.len() == per_polygon && p.iter().flatten().all(|v| v.is_finite()));
    fits.then_some(r)
}
