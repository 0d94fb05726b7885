//! A Monte Carlo path tracer for every object's mean radiosity: an oracle independent of any
//! discretisation. The patch reference assumes each shooter patch constant and values each
//! receiver patch at a few points; this one samples points uniformly over an object's area
//! and estimates the radiosity at each from the rendering equation of a diffuse scene,
//!
//! `B(x) = E(x) + rho(x) * integral over the hemisphere of B(y(w)) cos(w) / pi dw`,
//!
//! by next-event estimation (a point on an emitter, area-sampled, with a shadow ray) plus one
//! cosine-weighted bounce whose hit carries on the path, the two estimates of the emission
//! reaching a point combined by multiple importance sampling (the balance heuristic: each
//! weighted by its density over the sum of both), with Russian roulette on the path's
//! reflectance. Next-event estimation alone has an infinite variance where an emitter meets a
//! receiver along an edge (its `1 / r^2`), and its means there came out low; weighted, every
//! sample's contribution is bounded by the emission it sees. Faces
//! are one-sided as everywhere in miprad: a path that hits a polygon's back ends there (its
//! back is black), and an emitter lights only its front. The estimate is unbiased; its
//! standard error comes from the samples' own spread (for the per-patch reference,
//! [`patch_reference`], from the spread of independent stratified sets).
//!
//! It shares with the rest of the crate only scene loading and the reference's BVH.

use super::bvh::{Bvh, Ray};
use super::{ErrorParts, OwnError, Reference, ReferenceSettings, ReferenceStats};
use crate::radiosity::node::NodeId;
use crate::scene::{Rgb, Scene};
use glam::DVec3;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Samples per job: each job has its own random stream, so results do not depend on the
/// thread count.
const CHUNK: u64 = 4096;

/// Paths whose reflectance product falls below this continue by Russian roulette.
const ROULETTE_FROM: usize = 2;

/// How the path tracer samples.
#[derive(Clone, Debug, PartialEq)]
pub struct PathSettings {
    /// Points sampled on each object (each starts one path).
    pub paths_per_object: u64,
    pub seed: u64,
    pub threads: usize,
}

/// One object's mean radiosity and the standard error of that mean.
#[derive(Clone, Debug, PartialEq)]
pub struct PathMean {
    pub name: String,
    pub area: f64,
    pub mean: Rgb,
    /// Standard error of the mean of the channel sum, over that sum: the relative error of
    /// [`PathMean::mean`]'s total, as `ObjectMeans::relative` compares totals.
    pub relative_std_error: f64,
}

/// A triangle of a polygon, for area sampling.
#[derive(Clone, Copy)]
struct Tri {
    a: DVec3,
    e1: DVec3,
    e2: DVec3,
    polygon: u32,
}

impl Tri {
    fn point(&self, u: f64, v: f64) -> DVec3 {
        // Uniform on the triangle (the square-root map).
        let su = u.sqrt();
        self.a + self.e1 * (su * (1.0 - v)) + self.e2 * (su * v)
    }
}

/// Area-proportional sampling over a set of triangles.
#[derive(Default)]
struct Sampler {
    tris: Vec<Tri>,
    /// Cumulative weights, the last one the total.
    cumulative: Vec<f64>,
}

impl Sampler {
    fn new(scene: &Scene, keep: impl Fn(usize) -> f64) -> Sampler {
        let mut sampler = Sampler::default();
        for (p, poly) in scene.polygons.iter().enumerate() {
            let weight = keep(p);
            if weight > 0.0 {
                sampler.add(&poly.corners, poly.sides == 4, p, weight);
            }
        }
        sampler
    }

    /// The triangles of a polygon (or a node of one) with corners `c`, a quad's two halves
    /// along its 0-2 diagonal, each weighted by `weight` times its area; degenerate ones left out.
    fn add(&mut self, c: &[DVec3; 4], quad: bool, polygon: usize, weight: f64) {
        let parts: &[[usize; 3]] = if quad {
            &[[0, 1, 2], [0, 2, 3]]
        } else {
            &[[0, 1, 2]]
        };
        for &[i, j, k] in parts {
            let (e1, e2) = (c[j] - c[i], c[k] - c[i]);
            let area = 0.5 * e1.cross(e2).length();
            if area <= 0.0 {
                continue;
            }
            let total = self.total() + weight * area;
            self.tris.push(Tri {
                a: c[i],
                e1,
                e2,
                polygon: polygon as u32,
            });
            self.cumulative.push(total);
        }
    }

    fn total(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// A point and its polygon, with probability proportional to weight times area, from one
    /// uniform pair: `u` picks the triangle and, rescaled within the triangle's share, is its
    /// first coordinate, so a stratified pair stays stratified over the whole set.
    fn sample(&self, [u, v]: [f64; 2]) -> (DVec3, usize) {
        let t = u * self.total();
        let i = self
            .cumulative
            .partition_point(|&c| c <= t)
            .min(self.tris.len() - 1);
        let below = if i == 0 { 0.0 } else { self.cumulative[i - 1] };
        let share = self.cumulative[i] - below;
        let u = if share > 0.0 {
            ((t - below) / share).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let tri = &self.tris[i];
        (tri.point(u, v), tri.polygon as usize)
    }
}

/// One random stream per job (keyed by what the job is), so no result depends on the thread
/// count.
type Rng = super::solve::SplitMix;

fn stream(seed: u64, a: u64, b: u64) -> Rng {
    Rng::from_keys(seed, &[a, b])
}

/// `work(job)` for every job in `0..jobs` over `threads` threads, the results in job order.
fn parallel<T: Send>(jobs: usize, threads: usize, work: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let mut slots: Vec<Option<T>> = (0..jobs).map(|_| None).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads.clamp(1, jobs.max(1)))
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let job = next.fetch_add(1, Ordering::Relaxed);
                        if job >= jobs {
                            break done;
                        }
                        done.push((job, work(job)));
                    }
                })
            })
            .collect();
        for h in handles {
            match h.join() {
                Ok(done) => {
                    for (job, v) in done {
                        slots[job] = Some(v);
                    }
                }
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
    slots.into_iter().flatten().collect()
}

/// The uniform numbers of one path. The first [`STRATIFIED`] pairs it draws come from
/// `pairs` (stratified across the paths of a set, see [`Strata`]), every later pair and every
/// single number from the stream. Every pair and number is uniform on its own and independent of
/// the others within a path, so the estimate stays unbiased whichever draws a path takes.
struct Draws<'a> {
    pairs: &'a [[f64; 2]],
    used: usize,
    rng: &'a mut Rng,
}

impl<'a> Draws<'a> {
    fn new(pairs: &'a [[f64; 2]], rng: &'a mut Rng) -> Draws<'a> {
        Draws {
            pairs,
            used: 0,
            rng,
        }
    }

    /// Purely random draws.
    fn random(rng: &'a mut Rng) -> Draws<'a> {
        Draws::new(&[], rng)
    }

    fn pair(&mut self) -> [f64; 2] {
        match self.pairs.get(self.used) {
            Some(&p) => {
                self.used += 1;
                p
            }
            None => [self.rng.unit(), self.rng.unit()],
        }
    }

    fn unit(&mut self) -> f64 {
        self.rng.unit()
    }
}

/// Pairs a path draws from strata: the point on its patch, then at the first three vertices
/// the point on an emitter and the bounce's direction.
const STRATIFIED: usize = 7;

/// Padded jittered strata for a set of `m` paths: for each of the [`STRATIFIED`] pairs its own
/// random permutation of at least `m` cells of a grid on the unit square, path `i` taking cell
/// `i` of it, jittered within. Each pair is uniform for every path (a uniformly random cell,
/// uniform within it), so the mean stays unbiased; across the set the cells are taken without
/// replacement, which is where the variance goes down.
struct Strata {
    /// `pairs[i * STRATIFIED + k]`: path `i`'s pair `k`.
    pairs: Vec<[f64; 2]>,
}

impl Strata {
    fn new(m: usize, rng: &mut Rng) -> Strata {
        let sx = (m as f64).sqrt().ceil().max(1.0) as usize;
        let sy = m.div_ceil(sx).max(1);
        let mut pairs = vec![[0.0; 2]; m * STRATIFIED];
        let mut cells: Vec<u32> = (0..(sx * sy) as u32).collect();
        for k in 0..STRATIFIED {
            // Fisher-Yates over all cells; the first m are taken.
            for i in (1..cells.len()).rev() {
                let j = (rng.next() % (i as u64 + 1)) as usize;
                cells.swap(i, j);
            }
            for (i, &c) in cells[..m].iter().enumerate() {
                let (cx, cy) = ((c as usize % sx) as f64, (c as usize / sx) as f64);
                pairs[i * STRATIFIED + k] =
                    [(cx + rng.unit()) / sx as f64, (cy + rng.unit()) / sy as f64];
            }
        }
        Strata { pairs }
    }

    fn path(&self, i: usize) -> &[[f64; 2]] {
        &self.pairs[i * STRATIFIED..(i + 1) * STRATIFIED]
    }
}

/// The balance heuristic's weight of a sample drawn with density `this`, where another
/// strategy would have drawn it with density `other` (both per unit solid angle).
fn mis_weight(this: f64, other: f64) -> f64 {
    if this + other > 0.0 {
        this / (this + other)
    } else {
        0.0
    }
}

/// A cosine-distributed direction about the unit normal `n`.
fn cosine_direction(n: DVec3, d: &mut Draws) -> DVec3 {
    let [u, v] = d.pair();
    let r = u.sqrt();
    let phi = 2.0 * PI * v;
    let (t, b) = n.any_orthonormal_pair();
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - u).max(0.0).sqrt()).normalize()
}

struct Tracer<'a> {
    scene: &'a Scene,
    bvh: Bvh,
    emitters: Sampler,
    /// Offset of a ray's origin off its surface, and the margin kept short of a shadow ray's end.
    eps: f64,
}

impl<'a> Tracer<'a> {
    fn new(scene: &'a Scene) -> Tracer<'a> {
        Tracer {
            scene,
            bvh: Bvh::new(&scene.polygons),
            emitters: Sampler::new(scene, |p| scene.polygons[p].emission.iter().sum()),
            eps: super::solve::surface_epsilon(scene),
        }
    }

    /// The emitted part of `integral B(y) cos / pi dw` over the hemisphere of `x` on polygon
    /// `p` by next-event estimation, one sample, weighted against the bounce's chance of the
    /// same direction ([`Tracer::radiosity`] adds the bounce's share).
    fn direct(&self, x: DVec3, p: usize, d: &mut Draws) -> Rgb {
        // Drawn first, whether used or not, so each vertex takes the same pairs.
        let pair = d.pair();
        if self.emitters.tris.is_empty() {
            return [0.0; 3];
        }
        let n = self.scene.polygons[p].normal;
        let (y, q) = self.emitters.sample(pair);
        if q == p {
            return [0.0; 3];
        }
        let emitter = &self.scene.polygons[q];
        let d = y - x;
        let r2 = d.length_squared();
        if r2 <= 0.0 {
            return [0.0; 3];
        }
        let r = r2.sqrt();
        let (cx, cy) = (n.dot(d) / r, -emitter.normal.dot(d) / r);
        if cx <= 0.0 || cy <= 0.0 {
            return [0.0; 3];
        }
        let origin = x + n * self.eps;
        let ray = Ray::new(origin, y - origin);
        if self
            .bvh
            .occluded(&ray, 0.0, 1.0 - self.eps / r, [p as u32, q as u32])
        {
            return [0.0; 3];
        }
        // pdf(y) = weight_q / total, weight_q = sum(E_q) per unit area. Weighted against the
        // bounce's chance of the same direction (multiple importance sampling, the balance
        // heuristic): near an edge the emitter meets, `1 / r^2` makes this estimate's variance
        // infinite, and its finite means came out low (4 % along the edge in an L of an
        // emitting wall and a floor at 131,072 paths a patch); weighted, it is bounded by `E`.
        let density = self.emitter_density(q);
        let g = cx * cy / (PI * r2) / density;
        let w = mis_weight(density * r2 / cy, cx / PI);
        emitter.emission.map(|e| e * g * w)
    }

    /// The probability density per unit area with which [`Tracer::direct`] samples a point of
    /// emitter `q`.
    fn emitter_density(&self, q: usize) -> f64 {
        let weight: f64 = self.scene.polygons[q].emission.iter().sum();
        weight / self.emitters.total()
    }

    /// One path's estimate of `B(x)` at `x` on polygon `p`.
    fn radiosity(&self, x: DVec3, p: usize, d: &mut Draws) -> Rgb {
        let poly = &self.scene.polygons[p];
        let mut b = poly.emission;
        let mut through = poly.reflectance;
        let (mut x, mut p) = (x, p);
        for bounce in 0.. {
            if through.iter().all(|&t| t <= 0.0) {
                break;
            }
            let direct = self.direct(x, p, d);
            for k in 0..3 {
                b[k] += through[k] * direct[k];
            }
            let n = self.scene.polygons[p].normal;
            let w = cosine_direction(n, d);
            let ray = Ray::new(x + n * self.eps, w);
            let Some((t, q)) = self.bvh.closest_except(&ray, 0.0, f64::INFINITY, p as u32) else {
                break;
            };
            let hit = &self.scene.polygons[q as usize];
            let cos_hit = -hit.normal.dot(w);
            if cos_hit <= 0.0 {
                break; // its back: black
            }
            // The hit's emission, weighted against next-event estimation's chance of the same
            // point ([`Tracer::direct`]); that estimate carries the rest.
            if hit.is_emitter() {
                let cos_x = n.dot(w);
                let density = self.emitter_density(q as usize);
                let wb = mis_weight(cos_x / PI, density * t * t / cos_hit);
                for k in 0..3 {
                    b[k] += through[k] * hit.emission[k] * wb;
                }
            }
            for (t, r) in through.iter_mut().zip(hit.reflectance) {
                *t *= r;
            }
            if bounce + 1 >= ROULETTE_FROM {
                let keep = through.iter().cloned().fold(0.0, f64::max).min(0.95);
                if d.unit() >= keep {
                    break;
                }
                through = through.map(|t| t / keep);
            }
            x = ray.origin + w * t;
            p = q as usize;
        }
        b
    }
}

/// Every object's mean radiosity (objects of no area left out), in the scene's order.
pub fn object_means(scene: &Scene, s: &PathSettings) -> Vec<PathMean> {
    let tracer = Tracer::new(scene);
    let objects: Vec<(usize, Sampler)> = (0..scene.object_count())
        .map(|o| {
            (
                o,
                Sampler::new(scene, |p| (scene.polygons[p].object == o) as u8 as f64),
            )
        })
        .filter(|(_, sampler)| sampler.total() > 0.0)
        .collect();
    let chunks = s.paths_per_object.div_ceil(CHUNK) as usize;
    // Per job (a chunk of an object's paths): sums of B per channel, of the channel sum, and
    // of its square.
    let chunk_sums = parallel(objects.len() * chunks, s.threads, |job| {
        let (i, chunk) = (job / chunks, (job % chunks) as u64);
        let (o, sampler) = &objects[i];
        let mut rng = stream(s.seed, *o as u64, chunk);
        let mut acc = ([0.0; 3], 0.0, 0.0);
        for _ in 0..CHUNK.min(s.paths_per_object - chunk * CHUNK) {
            let (x, p) = sampler.sample([rng.unit(), rng.unit()]);
            let b = tracer.radiosity(x, p, &mut Draws::random(&mut rng));
            let total: f64 = b.iter().sum();
            for (a, v) in acc.0.iter_mut().zip(b) {
                *a += v;
            }
            acc.1 += total;
            acc.2 += total * total;
        }
        acc
    });
    // Summed per object in job order: the same bits whatever the thread count.
    let mut sums = vec![([0.0f64; 3], 0.0f64, 0.0f64); objects.len()];
    for (job, acc) in chunk_sums.into_iter().enumerate() {
        let entry = &mut sums[job / chunks];
        for (e, a) in entry.0.iter_mut().zip(acc.0) {
            *e += a;
        }
        entry.1 += acc.1;
        entry.2 += acc.2;
    }
    let n = s.paths_per_object as f64;
    objects
        .iter()
        .zip(sums)
        .map(|((o, sampler), (channels, total, squares))| {
            let mean = total / n;
            let variance = (squares / n - mean * mean).max(0.0) * n / (n - 1.0).max(1.0);
            PathMean {
                name: scene
                    .objects
                    .get(*o)
                    .cloned()
                    .unwrap_or_else(|| format!("object {o}")),
                area: sampler.total(),
                mean: channels.map(|c| c / n),
                relative_std_error: if mean > 0.0 {
                    (variance / n).sqrt() / mean
                } else {
                    0.0
                },
            }
        })
        .collect()
}

/// A camera image by path tracing: each pixel the mean over `paths_per_pixel` primary rays,
/// jittered over the pixel, of the radiance `B / pi` of the first front face hit (a back face
/// or nothing is black), `B` estimated by one path from the hit. Linear radiance, row 0 at the
/// top, framed as [`crate::render`] frames `camera` (the same frame and field of view), so the
/// two compare pixel for pixel.
pub fn render(
    scene: &Scene,
    camera: &crate::scene::Camera,
    width: u32,
    height: u32,
    paths_per_pixel: u32,
    seed: u64,
    threads: usize,
) -> crate::error::Result<crate::render::Image> {
    let (right, up, forward) = crate::render::camera_frame(camera)?;
    let t = (0.5 * camera.fov_y_deg).to_radians().tan();
    let aspect = f64::from(width) / f64::from(height.max(1));
    let tracer = Tracer::new(scene);
    let rows = parallel(height as usize, threads, |y| {
        let mut rng = stream(seed, 1 << 41, y as u64);
        (0..width)
            .map(|x| {
                let mut sum = [0.0f64; 3];
                for _ in 0..paths_per_pixel {
                    let nx = 2.0 * (f64::from(x) + rng.unit()) / f64::from(width) - 1.0;
                    let ny = 2.0 * (y as f64 + rng.unit()) / f64::from(height) - 1.0;
                    let dir = forward + right * (nx * t * aspect) - up * (ny * t);
                    let ray = Ray::new(camera.eye, dir);
                    let Some((h, q)) =
                        tracer
                            .bvh
                            .closest_except(&ray, 0.0, f64::INFINITY, u32::MAX)
                    else {
                        continue;
                    };
                    let q = q as usize;
                    if scene.polygons[q].normal.dot(dir) >= 0.0 {
                        continue;
                    }
                    let b = tracer.radiosity(camera.eye + dir * h, q, &mut Draws::random(&mut rng));
                    for (s, v) in sum.iter_mut().zip(b) {
                        *s += v;
                    }
                }
                let n = f64::from(paths_per_pixel.max(1)) * PI;
                sum.map(|v| (v / n) as f32)
            })
            .collect::<Vec<[f32; 3]>>()
    });
    Ok(crate::render::Image {
        width,
        height,
        radiance: rows.into_iter().flatten().collect(),
    })
}

/// Two images of one view compared over `block x block`-pixel blocks of luminance
/// (Rec. 709 weights): the RMS and the mean of `ours / theirs - 1` over the blocks, leaving out
/// the blocks that hold a light (a pixel above 10 times the median pixel's luminance in
/// `theirs`: its edge measures anti-aliasing, not radiosity), the dark ones (mean under 1e-3
/// of the median), and those that hold the view's outline (a pixel of `theirs` that sees
/// nothing, luminance exactly 0, beside lit ones: how much of the edge pixels a surface
/// covers is anti-aliasing too, and a block mostly empty turns a sliver's coverage into a
/// relative error of up to 100 %), and the ratio of the two images' mean luminance over the
/// blocks kept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageComparison {
    pub rms: f64,
    pub mean: f64,
    pub mean_ratio: f64,
    pub blocks: usize,
    /// Blocks left out for a light or for being dark.
    pub left_out: usize,
    /// Blocks left out for holding the view's outline.
    pub outline: usize,
}

/// See [`ImageComparison`]. `None` when the sizes differ or no block is kept.
pub fn compare_images(
    ours: &crate::render::Image,
    theirs: &crate::render::Image,
    block: u32,
) -> Option<ImageComparison> {
    compare_blocks(ours, theirs, block).map(|(c, _)| c)
}

/// [`compare_images`] and every block's `ours / theirs - 1`, row by row of blocks
/// (`width / block` a row), `None` for a block left out.
pub fn compare_blocks(
    ours: &crate::render::Image,
    theirs: &crate::render::Image,
    block: u32,
) -> Option<(ImageComparison, Vec<Option<f64>>)> {
    if ours.width != theirs.width || ours.height != theirs.height || block == 0 {
        return None;
    }
    let mut errors =
        Vec::with_capacity(((theirs.width / block) * (theirs.height / block)) as usize);
    let lum = |p: [f32; 3]| {
        0.2126 * f64::from(p[0]) + 0.7152 * f64::from(p[1]) + 0.0722 * f64::from(p[2])
    };
    let mut all: Vec<f64> = theirs.radiance.iter().map(|&p| lum(p)).collect();
    all.sort_by(f64::total_cmp);
    let median = all[all.len() / 2];
    let (mut sq, mut sum, mut n, mut left_out, mut outline, mut so, mut st) =
        (0.0, 0.0, 0usize, 0usize, 0usize, 0.0, 0.0);
    for by in 0..theirs.height / block {
        for bx in 0..theirs.width / block {
            let (mut a, mut b, mut light, mut empty) = (0.0, 0.0, false, false);
            for y in by * block..(by + 1) * block {
                for x in bx * block..(bx + 1) * block {
                    let i = (y * theirs.width + x) as usize;
                    let l = lum(theirs.radiance[i]);
                    light |= l > 10.0 * median;
                    empty |= l == 0.0;
                    a += lum(ours.radiance[i]);
                    b += l;
                }
            }
            let pixels = f64::from(block * block);
            if light || b / pixels < 1e-3 * median {
                left_out += 1;
                errors.push(None);
                continue;
            }
            if empty {
                outline += 1;
                errors.push(None);
                continue;
            }
            let e = a / b - 1.0;
            errors.push(Some(e));
            sq += e * e;
            sum += e;
            n += 1;
            so += a;
            st += b;
        }
    }
    (n > 0).then(|| {
        let c = ImageComparison {
            rms: (sq / n as f64).sqrt(),
            mean: sum / n as f64,
            mean_ratio: so / st,
            blocks: n,
            left_out,
            outline,
        };
        (c, errors)
    })
}

/// Independent sets a patch's paths are split into, each stratified on its own: the spread of
/// their means is the noise estimate, honest under stratification where the paths' own spread
/// would overstate it.
pub const REPLICAS: usize = 8;

/// How `paths` paths split into independent sets: `(sets, paths per set)`, at least two sets
/// (a spread needs two), at most [`REPLICAS`]; `sets x per set` of them are traced.
pub fn replicas(paths: u32) -> (usize, usize) {
    let n = paths.max(2) as usize;
    let sets = (n / 2).clamp(2, REPLICAS);
    (sets, n / sets)
}

/// Paths of a patch's pilot set (which only decides how the rest are shared out, see
/// [`allocate`]): a sixteenth of `paths`, none below 64.
fn pilot_paths(paths: u32) -> usize {
    if paths >= 64 {
        paths as usize / 16
    } else {
        0
    }
}

/// Paths per patch for the estimate: `paths` less the pilot's, on average, shared out to
/// minimise the area-weighted mean square relative error (`sum a_j c_j^2 / n_j` at a fixed
/// `sum n_j`, `c_j` a patch's relative spread per path: `n_j` proportional to
/// `sqrt(a_j) c_j`), an eighth of the average to every patch first. `c_j` comes from a pilot
/// set per patch traced by `pilot(job, paths)` (sums and squares per channel) and thrown away,
/// so the shares depend on no path the estimate uses and the estimate stays unbiased. Below 64
/// paths no pilot: the same for every patch.
fn allocate(
    paths: u32,
    jobs: usize,
    threads: usize,
    area: &(impl Fn(usize) -> f64 + Sync),
    pilot: impl Fn(usize, usize) -> ([f64; 3], [f64; 3]) + Sync,
) -> Vec<u32> {
    let n = pilot_paths(paths);
    if n == 0 {
        return vec![paths; jobs];
    }
    let per_path = parallel(jobs, threads, |job| {
        let (sum, sq) = pilot(job, n);
        let nf = n as f64;
        let mean = sum.map(|v| v / nf);
        let sd: [f64; 3] = std::array::from_fn(|k| {
            ((sq[k] / nf - mean[k] * mean[k]).max(0.0) * nf / (nf - 1.0)).sqrt()
        });
        (mean, sd)
    });
    let total_area: f64 = (0..jobs).map(area).sum();
    let weighted: f64 = (0..jobs)
        .map(|j| area(j) * per_path[j].0.iter().sum::<f64>() / 3.0)
        .sum();
    let (floor, _) = super::floor_and_lit_threshold(total_area, weighted);
    let w: Vec<f64> = per_path
        .iter()
        .enumerate()
        .map(|(j, (mean, sd))| {
            let c = (0..3).map(|k| sd[k] / mean[k].max(floor)).sum::<f64>() / 3.0;
            area(j).max(0.0).sqrt() * c
        })
        .collect();
    let main = (paths as usize - n) as f64;
    let base = (main / 8.0).floor().max(2.0);
    let rest = (main - base) * jobs as f64;
    let sum_w: f64 = w.iter().sum();
    w.iter()
        .map(|&wj| {
            let share = if sum_w > 0.0 {
                wj / sum_w
            } else {
                1.0 / jobs as f64
            };
            (base + (rest * share).floor()).min(f64::from(u32::MAX)) as u32
        })
        .collect()
}

/// The most paths a noise target ([`ReferenceSettings::noise`]) may trace, as a multiple of
/// `paths`: the Cornell box at level 4 needs about 4.5 for 0.5 % from 16,384 paths.
pub const MAX_PATH_SCALE: f64 = 16.0;

/// A further round's paths are those the noise says are missing times this, so that one round
/// usually reaches the target (the noise estimate is itself noisy).
const NOISE_MARGIN: f64 = 1.1;

/// The own error of per-patch means and standard errors `(mean, se, _)` in patch order: per
/// patch the channel-averaged relative standard error, floored as `compare` floors; the
/// area-weighted RMS over all patches and over the lit ones.
fn own_noise<T>(results: &[(Rgb, [f64; 3], T)], area: &impl Fn(usize) -> f64) -> OwnError {
    let mean3 = |b: &Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let total_area: f64 = (0..results.len()).map(area).sum();
    let weighted: f64 = (0..results.len())
        .map(|j| area(j) * mean3(&results[j].0))
        .sum();
    let (floor, threshold) = super::floor_and_lit_threshold(total_area, weighted);
    let mut sums = [[0.0f64; 2]; 2];
    for (j, (mean, se, _)) in results.iter().enumerate() {
        let e = (0..3).map(|k| se[k] / mean[k].max(floor)).sum::<f64>() / 3.0;
        let a = area(j);
        for (which, acc) in sums.iter_mut().enumerate() {
            if which == 1 && mean3(mean) < threshold {
                continue;
            }
            acc[0] += a;
            acc[1] += a * e * e;
        }
    }
    let parts = |[a, e2]: [f64; 2]| {
        let visibility = if a > 0.0 { (e2 / a).sqrt() } else { 0.0 };
        ErrorParts {
            visibility,
            quadrature: 0.0,
            total: visibility,
        }
    };
    OwnError {
        all: parts(sums[0]),
        lit: parts(sums[1]),
    }
}

/// A reference computed by path tracing: every patch of `s.level` valued by the mean of paths
/// from points uniform over its area, `s.paths` a patch on average, shared out by a pilot's
/// spread (`allocate`), in [`replicas`] independent sets, each set's first pairs of uniform
/// numbers stratified across its paths (`Strata`). Each
/// estimate is unbiased: the only error is Monte Carlo noise, and the own error estimate
/// ([`ErrorParts::visibility`], with no quadrature part) is the area-weighted RMS of the
/// per-patch standard errors (from the sets' spread), relative as [`super::compare`] measures.
pub fn patch_reference(scene: &Scene, s: &ReferenceSettings, threads: usize) -> Reference {
    let t0 = std::time::Instant::now();
    let tracer = Tracer::new(scene);
    let per_polygon = 1usize << (2 * s.level);
    let jobs = scene.polygons.len() * per_polygon;
    let area = |j: usize| {
        NodeId::from_position(s.level, (j % per_polygon) as u32)
            .area(&scene.polygons[j / per_polygon])
    };
    // Per patch: the sums of B and of B^2 per channel over one stratified set of `m` paths.
    let trace_set = |job: usize, m: usize, key: u64| {
        let (p, pos) = (job / per_polygon, (job % per_polygon) as u32);
        let mut patch = Sampler::default();
        let c = NodeId::from_position(s.level, pos).corners(&scene.polygons[p]);
        patch.add(&c, true, p, 1.0);
        if patch.tris.is_empty() {
            // A patch of no area (none of a valid polygon's): its paths start at a corner.
            patch.tris.push(Tri {
                a: c[0],
                e1: c[1] - c[0],
                e2: c[2] - c[0],
                polygon: p as u32,
            });
            patch.cumulative.push(0.0);
        }
        let mut rng = stream(s.seed, p as u64, u64::from(pos) | 1 << 40 | key << 48);
        let strata = Strata::new(m, &mut rng);
        let (mut sum, mut sq) = ([0.0f64; 3], [0.0f64; 3]);
        for i in 0..m {
            let mut d = Draws::new(strata.path(i), &mut rng);
            // The patch's point from its first pair.
            let (x, _) = patch.sample(d.pair());
            let b = tracer.radiosity(x, p, &mut d);
            for k in 0..3 {
                sum[k] += b[k];
                sq[k] += b[k] * b[k];
            }
        }
        (sum, sq)
    };
    let paths = allocate(s.paths, jobs, threads, &area, |job, m| trace_set(job, m, 0));
    // One round: per patch, mean per channel and standard error of the mean per channel, from
    // independent sets (keys `first` and up) whose spread gives the mean's standard error,
    // and the paths traced.
    let round = |paths: &[u32], first: u64| {
        parallel(jobs, threads, |job| {
            let (sets, m) = replicas(paths[job]);
            let means: Vec<Rgb> = (first..first + sets as u64)
                .map(|r| trace_set(job, m, r).0.map(|v| v / m as f64))
                .collect();
            let rf = sets as f64;
            let mean: Rgb = std::array::from_fn(|k| means.iter().map(|b| b[k]).sum::<f64>() / rf);
            let se: [f64; 3] = std::array::from_fn(|k| {
                let var = means.iter().map(|b| (b[k] - mean[k]).powi(2)).sum::<f64>() / (rf - 1.0);
                (var / rf).sqrt()
            });
            (mean, se, sets * m)
        })
    };
    let mut results = round(&paths, 1);
    let mut own_error = own_noise(&results, &area);
    // Further rounds while the lit noise is above the target: each an independent estimate
    // with the first round's shares scaled by what the noise says is missing (the noise
    // falls as one over the root of the paths), pooled with the rounds before weighted by
    // paths. The weights depend on no path of the round they weigh; the rounds' sizes depend
    // on the scene-wide noise of the rounds before, in which any one patch is one of
    // thousands, so the pooled mean is unbiased to that degree.
    let mut scale = 1.0;
    let mut next_key = 1 + REPLICAS as u64;
    while s.noise > 0.0 && own_error.lit.total > s.noise && scale < MAX_PATH_SCALE {
        let want =
            ((own_error.lit.total / s.noise).powi(2) * NOISE_MARGIN * scale).min(MAX_PATH_SCALE);
        let more: Vec<u32> = paths
            .iter()
            .map(|&n| {
                ((want - scale) * f64::from(n))
                    .ceil()
                    .clamp(2.0, f64::from(u32::MAX)) as u32
            })
            .collect();
        let extra = round(&more, next_key);
        next_key += REPLICAS as u64;
        for (r, e) in results.iter_mut().zip(extra) {
            let (n1, n2) = (r.2 as f64, e.2 as f64);
            let n = n1 + n2;
            r.0 = std::array::from_fn(|k| (n1 * r.0[k] + n2 * e.0[k]) / n);
            r.1 =
                std::array::from_fn(|k| ((n1 * r.1[k]).powi(2) + (n2 * e.1[k]).powi(2)).sqrt() / n);
            r.2 += e.2;
        }
        scale = want;
        own_error = own_noise(&results, &area);
    }
    let traced: usize = results.iter().map(|r| r.2).sum::<usize>() + pilot_paths(s.paths) * jobs;
    let results: Vec<(Rgb, [f64; 3])> = results.into_iter().map(|(m, se, _)| (m, se)).collect();
    let trace_time_s = t0.elapsed().as_secs_f64();
    Reference {
        level: s.level,
        radiosity: results
            .chunks(per_polygon)
            .map(|c| c.iter().map(|(m, _)| *m).collect())
            .collect(),
        error_estimate: own_error.all.total,
        own_error,
        settings: s.clone(),
        stats: ReferenceStats {
            patches: jobs,
            rays_cast: traced as u64,
            form_factor_time_s: trace_time_s,
            threads,
            ..ReferenceStats::default()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Polygon;

    /// Every pair of every path lies in its own cell of the grid (no two paths share one) and
    /// inside the unit square; the pairs of one path come from independent permutations (the
    /// slots' cells differ from each other for most paths).
    #[test]
    fn strata_take_each_cell_once_per_pair() {
        for m in [1usize, 7, 50, 64, 2048] {
            let mut rng = stream(3, 1, m as u64);
            let strata = Strata::new(m, &mut rng);
            let sx = (m as f64).sqrt().ceil() as usize;
            let sy = m.div_ceil(sx);
            let mut same_cell_as_slot0 = 0;
            for k in 0..STRATIFIED {
                let mut seen = vec![false; sx * sy];
                for i in 0..m {
                    let [u, v] = strata.path(i)[k];
                    assert!(
                        (0.0..1.0).contains(&u) && (0.0..1.0).contains(&v),
                        "{u} {v}"
                    );
                    let cell = (v * sy as f64) as usize * sx + (u * sx as f64) as usize;
                    assert!(!seen[cell], "m {m}, pair {k}: cell {cell} twice");
                    seen[cell] = true;
                    let [u0, v0] = strata.path(i)[0];
                    let cell0 = (v0 * sy as f64) as usize * sx + (u0 * sx as f64) as usize;
                    same_cell_as_slot0 += usize::from(k > 0 && cell == cell0);
                }
            }
            if m >= 50 {
                // Independent permutations agree on a path's cell about once per slot.
                assert!(
                    same_cell_as_slot0 < 3 * STRATIFIED,
                    "m {m}: {same_cell_as_slot0}"
                );
            }
        }
    }

    /// The shares follow `sqrt(area) x relative spread` after an eighth of the average to every
    /// patch, use the paths the pilot leaves (to within one a patch, from rounding down), and
    /// fall back to the same for every patch below 64 paths.
    #[test]
    fn paths_are_shared_out_by_area_and_spread() {
        // Four patches, all of mean 1 per channel: areas 1, 1, 4, 1 and per-path spreads 0, 1,
        // 1, 2, so weights 0, 1, 2, 2.
        let areas = [1.0, 1.0, 4.0, 1.0];
        let sds = [0.0, 1.0, 1.0, 2.0];
        let pilot = |job: usize, n: usize| {
            let nf = n as f64;
            // Sums that give mean 1 and sample standard deviation sds[job].
            let sq = nf * (1.0 + sds[job] * sds[job] * (nf - 1.0) / nf);
            ([nf; 3], [sq; 3])
        };
        let shares = allocate(1600, 4, 2, &|j| areas[j], pilot);
        // Pilot 100, 1,500 a patch left: 187 to each, 4 x 1,313 = 5,252 shared 0 : 1 : 2 : 2.
        assert_eq!(shares, vec![187, 187 + 1050, 187 + 2100, 187 + 2100]);
        let total: u32 = shares.iter().sum();
        assert!(total <= 4 * 1500 && total + 4 > 4 * 1500, "{total}");
        assert_eq!(allocate(63, 4, 2, &|j| areas[j], pilot), vec![63; 4]);
    }

    /// A pair's first number picks the triangle by area and is reused, rescaled, inside it:
    /// a grid of pairs lands on each triangle in proportion to its area, uniformly within.
    #[test]
    fn sampler_maps_a_pair_onto_the_triangles_by_area() {
        // Two triangles of areas 1 and 3 (a quad of 4 x 1 cut unevenly as two polygons).
        let tri = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
            Polygon::new(&[a, b, c].map(DVec3::from), [0.5; 3], [1.0; 3], 0)
        };
        let scene = Scene::from_polygons(
            "two",
            vec![
                tri([0., 0., 0.], [2., 0., 0.], [0., 1., 0.]),
                tri([2., 0., 0.], [8., 0., 0.], [2., 1., 0.]),
            ],
            vec!["two".into()],
        );
        let sampler = Sampler::new(&scene, |_| 1.0);
        assert!((sampler.total() - 4.0).abs() < 1e-12);
        let n = 200;
        let mut on = [0usize; 2];
        for i in 0..n {
            for j in 0..n {
                let pair = [(i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64];
                let (x, p) = sampler.sample(pair);
                on[p] += 1;
                assert!(x.z == 0.0 && x.y >= 0.0 && x.y <= 1.0, "{x}");
                let inside = if p == 0 {
                    x.x >= 0.0 && x.x / 2.0 + x.y <= 1.0 + 1e-12
                } else {
                    x.x >= 2.0 && (x.x - 2.0) / 6.0 + x.y <= 1.0 + 1e-12
                };
                assert!(inside, "{x} not on triangle {p}");
            }
        }
        assert_eq!(on, [n * n / 4, 3 * n * n / 4]);
    }

    fn settings(paths: u64) -> PathSettings {
        PathSettings {
            paths_per_object: paths,
            seed: 7,
            threads: 2,
        }
    }

    fn quad(c: [[f64; 3]; 4], rho: f64, e: f64, object: usize) -> Polygon {
        let c = c.map(DVec3::from);
        Polygon::new(&c, [rho; 3], [e; 3], object)
    }

    /// The unit cube, every face emitting 1 and reflecting `rho`, each turned to look in.
    fn closed_unit_cube(rho: f64) -> Scene {
        let faces = [
            [[0., 0., 0.], [0., 1., 0.], [1., 1., 0.], [1., 0., 0.]],
            [[0., 0., 1.], [1., 0., 1.], [1., 1., 1.], [0., 1., 1.]],
            [[0., 0., 0.], [1., 0., 0.], [1., 0., 1.], [0., 0., 1.]],
            [[0., 1., 0.], [0., 1., 1.], [1., 1., 1.], [1., 1., 0.]],
            [[0., 0., 0.], [0., 0., 1.], [0., 1., 1.], [0., 1., 0.]],
            [[1., 0., 0.], [1., 1., 0.], [1., 1., 1.], [1., 0., 1.]],
        ];
        let polygons: Vec<Polygon> = faces
            .iter()
            .map(|&c| {
                let poly = quad(c, rho, 1.0, 0);
                let centre = poly.corners.iter().sum::<DVec3>() / 4.0;
                if poly.normal.dot(DVec3::splat(0.5) - centre) > 0.0 {
                    poly
                } else {
                    quad([c[3], c[2], c[1], c[0]], rho, 1.0, 0)
                }
            })
            .collect();
        for poly in &polygons {
            let centre = poly.corners.iter().sum::<DVec3>() / 4.0;
            assert!(
                poly.normal.dot(DVec3::splat(0.5) - centre) > 0.0,
                "a face looks out"
            );
        }
        Scene::from_polygons("cube", polygons, vec!["cube".into()])
    }

    /// Two unit squares facing each other at distance 1: the lower emits 1 and reflects
    /// nothing, the upper reflects 1 and emits nothing. The upper's mean radiosity is the
    /// square-to-square form factor, 0.199825 (the closed form of parallel equal squares).
    #[test]
    fn parallel_squares_receive_the_closed_form_factor() {
        let lower = quad(
            [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
            0.0,
            1.0,
            0,
        );
        let upper = quad(
            [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
            1.0,
            0.0,
            1,
        );
        let scene = Scene::from_polygons(
            "squares",
            vec![lower, upper],
            vec!["lower".into(), "upper".into()],
        );
        let means = object_means(&scene, &settings(200_000));
        let upper = &means[1];
        // F = (2/(pi w^2)) [ ln(x^2 / (1 + 2 w^2))^(1/2)... ] for w = 1: 0.1998243.
        let exact = 0.199_824_3;
        let got = upper.mean[0];
        assert!(
            (got - exact).abs() < 4.0 * upper.relative_std_error * got,
            "{got} against {exact} (std error {})",
            upper.relative_std_error
        );
        assert!(
            upper.relative_std_error < 3e-3,
            "{}",
            upper.relative_std_error
        );
        assert_eq!(means[0].mean, [1.0; 3]);
    }

    /// A closed unit cube, inward faces, every face emitting 1 and reflecting rho: the
    /// radiosity is `1 / (1 - rho)` everywhere.
    #[test]
    fn closed_cube_is_the_geometric_series() {
        let rho = 0.8;
        let scene = closed_unit_cube(rho);
        let means = object_means(&scene, &settings(200_000));
        let exact = 1.0 / (1.0 - rho);
        let got = means[0].mean[0];
        let se = means[0].relative_std_error;
        assert!(
            (got - exact).abs() < 4.0 * se * exact,
            "{got} against {exact} ({se})"
        );
        assert!(se < 1e-2, "{se}");
    }

    /// Inside the closed cube of uniform emission every pixel's radiance is
    /// `E / (1 - rho) / pi`: the image's mean within 4 standard errors of the pixels' spread.
    #[test]
    fn a_path_traced_image_inside_a_closed_cube_is_its_closed_form_radiance() {
        let rho = 0.5;
        let scene = closed_unit_cube(rho);
        let camera = crate::scene::Camera {
            eye: DVec3::new(0.5, 0.4, 0.3),
            target: DVec3::new(1.0, 1.0, 0.8),
            up: DVec3::Z,
            fov_y_deg: 90.0,
        };
        let img = render(&scene, &camera, 32, 24, 16, 3, 2).unwrap();
        assert_eq!(
            (img.width, img.height, img.radiance.len()),
            (32, 24, 32 * 24)
        );
        let v: Vec<f64> = img.radiance.iter().map(|p| f64::from(p[0])).collect();
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let exact = 1.0 / (1.0 - rho) / PI;
        let se = (var / n).sqrt();
        assert!(
            (mean - exact).abs() < 4.0 * se,
            "{mean} against {exact} (+-{se})"
        );
        assert!(se < 0.01 * exact, "{se}");
    }

    /// The block comparison: an image against itself is exact; ten percent brighter everywhere
    /// is 10 % in RMS and mean; a block holding a light is left out, and one holding the
    /// view's outline (a pixel that sees nothing beside lit ones).
    #[test]
    fn image_comparison_measures_blocks_and_leaves_out_lights_and_the_outline() {
        let flat = |v: f32| crate::render::Image {
            width: 16,
            height: 16,
            radiance: vec![[v; 3]; 256],
        };
        let a = flat(1.0);
        let same = compare_images(&a, &a, 8).unwrap();
        assert_eq!(
            (same.rms, same.mean, same.mean_ratio, same.blocks),
            (0.0, 0.0, 1.0, 4)
        );
        let b = flat(1.1);
        let c = compare_images(&b, &a, 8).unwrap();
        assert!(
            (c.rms - 0.1).abs() < 1e-6 && (c.mean - 0.1).abs() < 1e-6,
            "{c:?}"
        );
        let mut lit = flat(1.0);
        lit.radiance[0] = [100.0; 3];
        let d = compare_images(&b, &lit, 8).unwrap();
        assert_eq!((d.blocks, d.left_out, d.outline), (3, 1, 0));
        // A sliver at the outline: the last block's top row sees nothing in theirs, and ours
        // covers it (coverage, 1/8 of the block off): that block is left out, not counted.
        let mut rim = flat(1.0);
        for x in 8..16 {
            rim.radiance[8 * 16 + x] = [0.0; 3];
        }
        let e = compare_images(&a, &rim, 8).unwrap();
        assert_eq!((e.blocks, e.left_out, e.outline), (3, 0, 1));
        assert_eq!((e.rms, e.mean), (0.0, 0.0));
        // A block entirely black in theirs is dark, not outline.
        let mut hole = flat(1.0);
        for y in 0..8 {
            for x in 0..8 {
                hole.radiance[y * 16 + x] = [0.0; 3];
            }
        }
        let f = compare_images(&a, &hole, 8).unwrap();
        assert_eq!((f.blocks, f.left_out, f.outline), (3, 1, 0));
        assert!(compare_images(&a, &flat(1.0), 0).is_none());
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let lower = quad(
            [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
            0.5,
            1.0,
            0,
        );
        let upper = quad(
            [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
            0.7,
            0.0,
            1,
        );
        let scene = Scene::from_polygons("s", vec![lower, upper], vec!["a".into(), "b".into()]);
        let one = object_means(
            &scene,
            &PathSettings {
                threads: 1,
                ..settings(10_000)
            },
        );
        let three = object_means(
            &scene,
            &PathSettings {
                threads: 3,
                ..settings(10_000)
            },
        );
        // Chunks sum in a thread-dependent order: equal to rounding.
        for (a, b) in one.iter().zip(&three) {
            for k in 0..3 {
                assert!((a.mean[k] - b.mean[k]).abs() <= 1e-12 * a.mean[k].abs().max(1.0));
            }
        }
    }
}
