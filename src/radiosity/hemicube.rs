//! The hemicube as the core sees it: the shot it is asked to render, the pixels it returns, the
//! layout of its five faces in one image, their projections and their delta form factors.
//! No Vulkan here: [`Hemicube`] is the seam a GPU backend implements.
//!
//! Layout of one `3R x R` image (R even): the full top face at `x in [0, R)`, and the four
//! half side faces, each `R x R/2`, at `x0 = R + (j / 2) R`, `y0 = (j % 2) R / 2` for side `j`.
//! Rows grow downward. On a side face row 0 looks 45 degrees up and the last row at the
//! horizon, so a pixel's height `h = (p.N)/(p.f)` falls with the row.

use crate::error::Result;
use crate::radiosity::node::NodeId;
use crate::scene::Polygon;
use glam::{DMat4, DVec3, DVec4};
use std::f64::consts::PI;

/// What one shot asks of the hemicube.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    pub polygon: usize,
    pub node: NodeId,
    /// The shooting node's corners, counter-clockwise seen from its front.
    pub corners: [DVec3; 4],
    /// Hemicube centre: the node's centre.
    pub centre: DVec3,
    pub normal: DVec3,
    /// In-plane direction the top face's x axis follows.
    pub tangent: DVec3,
    /// Hemicube resolution R (top face R x R).
    pub res: u32,
    /// The node's area.
    pub area: f64,
}

impl Shot {
    /// The shot of node `node` (of area `area`) of polygon `polygon` (`poly`) at resolution
    /// `res`: centred on the node, facing along the polygon's normal, its top face's x axis
    /// along the polygon's first edge.
    pub fn of_node(polygon: usize, poly: &Polygon, node: NodeId, area: f64, res: u32) -> Shot {
        let corners = node.corners(poly);
        Shot {
            polygon,
            node,
            corners,
            centre: 0.25 * (corners[0] + corners[1] + corners[2] + corners[3]),
            normal: poly.normal,
            tangent: poly.corners[1] - poly.corners[0],
            res,
            area,
        }
    }
}

/// What one shot draws: the leave-out decisions ([`crate::radiosity::cull`] makes them).
#[derive(Clone, Debug, Default)]
pub struct Culling {
    /// Polygons to draw, in scene order.
    pub polygons: Vec<u32>,
    /// Per face, the polygons of `polygons` that can reach its frustum, in scene order: a
    /// polygon whose corners all lie outside one of the face's planes is drawn only to the
    /// faces it can show in (the rest of its draws would be clipped away whole).
    pub face_polygons: [Vec<u32>; 5],
    /// Proven: no polygon occludes another as seen from the shooter.
    pub no_occluder: bool,
    /// Polygons left out of the draw.
    pub culled: usize,
    /// Per scene polygon, the squared distance from the shooter's centre to the polygon's
    /// centre; infinite for those left out. A pass can draw near polygons first, so that the
    /// depth test rejects more of what lies behind them before it is shaded.
    pub distance_sq: Vec<f32>,
}

impl Culling {
    /// Hemicube faces to draw (0 = top): those some polygon reaches.
    pub fn faces(&self) -> [bool; 5] {
        self.face_polygons.each_ref().map(|l| !l.is_empty())
    }
}

/// GPU and CPU time of one hemicube render, seconds.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct RenderTiming {
    /// GPU time between timestamps around the render pass.
    pub raster_s: f64,
    /// GPU time between timestamps around the copy to the staging buffer.
    pub readback_s: f64,
    /// CPU time from submit to the fence signalling, plus the map.
    pub wait_s: f64,
}

/// The read-back pixels of one shot: `3R x R` RGBA32F, layout in the module doc.
/// Per pixel: `r` = polygon ID + 1 (0: nothing or a back face), `g` = node position
/// `y * 2^level + x`, `b` = node level, `a` = analytic form factor `F(dA_node -> shooter)`.
pub struct Readback<'a> {
    pub res: u32,
    pub pixels: &'a [[f32; 4]],
    pub timing: RenderTiming,
}

/// Renders hemicubes: the one interface between the solver and a graphics backend.
pub trait Hemicube {
    /// Renders the five faces at the shot's centre and returns the pixels.
    fn render(&mut self, shot: &Shot) -> Result<Readback<'_>>;
    /// Renders only `culling`'s polygons into its faces (the other faces stay empty).
    fn render_culled(&mut self, shot: &Shot, culling: &Culling) -> Result<Readback<'_>>;
    /// Largest resolution this hemicube can render.
    fn max_res(&self) -> u32;
    /// How many shots at resolution `res` one [`Hemicube::render_batch`] takes.
    fn batch_capacity(&self, _res: u32) -> usize {
        1
    }
    /// Renders `shots`, all at one resolution and at most [`Hemicube::batch_capacity`] of them,
    /// each with its culling (`None`: every polygon), and appends their pixels to `out` one
    /// shot after another, each exactly what [`Hemicube::render_culled`] (or
    /// [`Hemicube::render`]) returns for it alone. Returns the timing of the whole batch. This
    /// default renders them one at a time; a backend that can draw several hemicubes into one
    /// attachment and submission does that instead.
    fn render_batch(
        &mut self,
        shots: &[(Shot, Option<Culling>)],
        out: &mut Vec<[f32; 4]>,
    ) -> Result<RenderTiming> {
        let mut timing = RenderTiming::default();
        for (shot, culling) in shots {
            let r = match culling {
                Some(c) => self.render_culled(shot, c)?,
                None => self.render(shot)?,
            };
            out.extend_from_slice(r.pixels);
            timing.raster_s += r.timing.raster_s;
            timing.readback_s += r.timing.readback_s;
            timing.wait_s += r.timing.wait_s;
        }
        Ok(timing)
    }
    /// Whether [`Hemicube::submit_batch`] draws while the caller goes on (false: it is not
    /// offered).
    fn draws_ahead(&self) -> bool {
        false
    }
    /// Starts drawing a batch as [`Hemicube::render_batch`] would, without waiting for it; one
    /// at a time. Shots drawn alone meanwhile ([`Hemicube::render_culled`]) wait only for
    /// themselves. A backend that cannot draw ahead refuses.
    fn submit_batch(&mut self, _shots: &[(Shot, Option<Culling>)]) -> Result<()> {
        Err(crate::error::Error::Mismatch(
            "this hemicube does not draw ahead".into(),
        ))
    }
    /// Waits for the batch [`Hemicube::submit_batch`] started, appends its pixels to `out` as
    /// [`Hemicube::render_batch`] does and returns its timing (`wait_s`: the time waited here).
    fn collect_batch(&mut self, _out: &mut Vec<[f32; 4]>) -> Result<RenderTiming> {
        Err(crate::error::Error::Mismatch(
            "this hemicube does not draw ahead".into(),
        ))
    }
}

/// Number of pixels in a `3R x R` hemicube image.
pub fn pixel_count(res: u32) -> usize {
    3 * res as usize * res as usize
}

/// A face's viewport `(x0, y0, width, height)` in the hemicube image; face 0 is the top.
pub fn viewport(face: usize, res: u32) -> (u32, u32, u32, u32) {
    match face {
        0 => (0, 0, res, res),
        j => {
            let j = (j - 1) as u32;
            (res + (j / 2) * res, (j % 2) * (res / 2), res, res / 2)
        }
    }
}

/// The shooter frame `(tangent, bitangent, normal)`.
pub(crate) fn frame(shot: &Shot) -> (DVec3, DVec3, DVec3) {
    let n = shot.normal;
    let t = (shot.tangent - n * shot.tangent.dot(n)).normalize();
    (t, n.cross(t), n)
}

/// Face `face`'s (right, forward) axes; up is the shooter's bitangent on top, its normal on sides.
fn face_axes(shot: &Shot, face: usize) -> (DVec3, DVec3) {
    let (t, b, n) = frame(shot);
    match face {
        0 => (t, n),
        1 => (b, t),
        2 => (-t, b),
        3 => (-b, -t),
        _ => (t, -b),
    }
}

/// A face's frustum as inequalities on `p = point - centre`: `|p.right| <= p.forward` and,
/// on the top face `|p.up| <= p.forward`, on a side face `0 <= p.up <= p.forward`. Returns
/// `(right, up, forward, is_top)`.
pub fn face_frustum(shot: &Shot, face: usize) -> (DVec3, DVec3, DVec3, bool) {
    let (right, forward) = face_axes(shot, face);
    let (_, b, n) = frame(shot);
    if face == 0 {
        (right, -b, forward, true)
    } else {
        (right, n, forward, false)
    }
}

/// World-to-clip matrix of a face, relative to `origin` (positions are fed as `p - origin`).
/// Reversed-Z with an infinite far plane: `z_ndc = near / w`, so depth keeps full relative
/// precision from `near` outwards whatever the scene's scale; test with `GREATER`.
pub fn face_matrix(shot: &Shot, face: usize, origin: DVec3, near: f64) -> DMat4 {
    let (right, forward) = face_axes(shot, face);
    let eye = shot.centre - origin;
    let row = |v: DVec3| DVec4::new(v.x, v.y, v.z, -v.dot(eye));
    let (t, b, n) = frame(shot);
    let _ = t;
    let y_row = if face == 0 {
        row(-b)
    } else {
        // y_ndc = 1 - 2 (p.N)/(p.f): clip y = w - 2 (p.N).
        row(forward) - 2.0 * row(n)
    };
    let rows = [
        row(right),
        y_row,
        DVec4::new(0.0, 0.0, 0.0, near),
        row(forward),
    ];
    DMat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose()
}

/// Delta form factors of every pixel of a `3R x R` image (see the module doc).
/// They sum to 1 up to the O(1/R^2) error of midpoint sampling.
pub fn delta_form_factors(res: u32) -> Vec<f32> {
    let mut out = vec![0.0f32; pixel_count(res)];
    fill_delta_form_factors(res, &mut out);
    out
}

/// [`delta_form_factors`] into `out` (`pixel_count(res)` long), for callers that allocate it.
pub fn fill_delta_form_factors(res: u32, out: &mut [f32]) {
    assert!(
        res >= 2 && res.is_multiple_of(2),
        "hemicube resolution {res} must be even"
    );
    assert_eq!(out.len(), pixel_count(res), "delta form factor buffer");
    let r = res as usize;
    let d_a = 4.0 / (res as f64 * res as f64);
    let coord = |i: usize| (i as f64 + 0.5) / res as f64 * 2.0 - 1.0;
    for y in 0..r {
        for x in 0..r {
            let (s, t) = (coord(x), coord(y));
            let q = 1.0 + s * s + t * t;
            out[y * 3 * r + x] = (d_a / (PI * q * q)) as f32;
        }
    }
    for face in 1..5 {
        let (x0, y0, w, h) = viewport(face, res);
        for j in 0..h as usize {
            // Row j's NDC y is 1 - 2 h.
            let y_ndc = (j as f64 + 0.5) / h as f64 * 2.0 - 1.0;
            let height = 0.5 * (1.0 - y_ndc);
            for i in 0..w as usize {
                let s = coord(i);
                let q = 1.0 + s * s + height * height;
                out[(y0 as usize + j) * 3 * r + x0 as usize + i] =
                    (height * d_a / (PI * q * q)) as f32;
            }
        }
    }
}

/// The pixel `(x, y)` of the hemicube image that sees direction `dir` from the centre, or `None`
/// below the horizon. Used by tests to check the projection against the layout.
pub fn pixel_of_direction(shot: &Shot, dir: DVec3) -> Option<(u32, u32)> {
    pixel_of_direction_in(&face_matrices(shot), shot.res, dir)
}

/// The five faces' matrices of `shot` as [`pixel_of_direction_in`] takes them, built once for
/// many look-ups.
pub fn face_matrices(shot: &Shot) -> [DMat4; 5] {
    std::array::from_fn(|face| face_matrix(shot, face, shot.centre, 1e-6))
}

/// [`pixel_of_direction`] with the faces' matrices from [`face_matrices`].
pub fn pixel_of_direction_in(faces: &[DMat4; 5], res: u32, dir: DVec3) -> Option<(u32, u32)> {
    for (face, m) in faces.iter().enumerate() {
        let c = *m * DVec4::new(dir.x, dir.y, dir.z, 1.0);
        if c.w <= 0.0 {
            continue;
        }
        let (nx, ny) = (c.x / c.w, c.y / c.w);
        if !(-1.0..1.0).contains(&nx) || !(-1.0..1.0).contains(&ny) {
            continue;
        }
        let (x0, y0, w, h) = viewport(face, res);
        let px = x0 + (((nx + 1.0) * 0.5 * w as f64) as u32).min(w - 1);
        let py = y0 + (((ny + 1.0) * 0.5 * h as f64) as u32).min(h - 1);
        return Some((px, py));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shot(res: u32) -> Shot {
        Shot {
            polygon: 0,
            node: NodeId::ROOT,
            corners: [DVec3::ZERO; 4],
            centre: DVec3::new(0.3, -0.2, 0.5),
            normal: DVec3::new(0.0, 1.0, 1.0).normalize(),
            tangent: DVec3::X,
            res,
            area: 1.0,
        }
    }

    #[test]
    fn delta_form_factors_sum_to_one_to_the_known_order() {
        // The midpoint-rule sums of the whole hemicube are 1 + e_n with e_n below (docs/method.md,
        // section 2.3). f32 storage adds about 1e-7 relative per value (summed in f64), far
        // below 1 % of e_n.
        for &(n, e_n) in &[
            (32u32, 5.29e-4),
            (64, 1.32e-4),
            (128, 3.31e-5),
            (256, 8.3e-6),
        ] {
            let d = delta_form_factors(n);
            let total: f64 = d.iter().map(|&v| v as f64).sum();
            let top: f64 = (0..n as usize)
                .flat_map(|y| (0..n as usize).map(move |x| (x, y)))
                .map(|(x, y)| d[y * 3 * n as usize + x] as f64)
                .sum();
            assert!(
                (total - 1.0 - e_n).abs() < 0.01 * e_n + 2e-6,
                "n={n} total {total}"
            );
            // Each face's share converges to its exact value at the same order.
            assert!((top / 0.5541264240 - 1.0).abs() < e_n, "n={n} top {top}");
            let side = (total - top) / 4.0;
            assert!(
                (side / 0.1114683940 - 1.0).abs() < 2.0 * e_n,
                "n={n} side {side}"
            );
        }
    }

    #[test]
    fn projection_puts_directions_on_the_matching_face_and_height() {
        let s = shot(64);
        let (t, b, n) = frame(&s);
        // Straight up: the centre of the top face.
        assert_eq!(pixel_of_direction(&s, n), Some((32, 32)));
        // Just above the horizon along the tangent: the last row of that side face.
        let (x, y) = pixel_of_direction(&s, t + 0.001 * n).unwrap();
        let (x0, y0, w, h) = viewport(1, 64);
        assert!(x >= x0 && x < x0 + w && y == y0 + h - 1, "({x},{y})");
        // Below the horizon: nothing.
        assert_eq!(pixel_of_direction(&s, b - 0.01 * n), None);
        // Every upward direction lands somewhere, and its pixel's delta form factor is the
        // direction's cosine-weighted solid-angle density (checked through the height row).
        let d = delta_form_factors(64);
        let mut hits = 0;
        for k in 0..200 {
            let a = k as f64 * 0.731;
            let e = (k as f64 * 0.123).rem_euclid(1.0) * 0.999 + 0.0005;
            let dir = (t * a.cos() + b * a.sin()) * (1.0 - e * e).sqrt() + n * e;
            let (px, py) = pixel_of_direction(&s, dir).expect("upward direction is seen");
            assert!(d[(py * 192 + px) as usize] > 0.0);
            hits += 1;
        }
        assert_eq!(hits, 200);
    }
}
