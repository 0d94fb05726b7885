//! Camera images of a solution: the radiosity of every polygon's finest nodes uploaded as one
//! tile per polygon of an RGBA32F atlas, drawn from a pinhole camera by [`crate::vk::view`],
//! and written as EXR (linear radiance) or PNG (sRGB, tone-mapped).
//!
//! What a pixel holds: the radiance `B / pi` of the surface point it sees through its centre,
//! `B` reconstructed bilinearly between the centres of the polygon's leaves (constant over the
//! outer half patch along the polygon's edges, so no tile reads its neighbour). Surfaces are
//! one-sided: back faces are culled, so from outside a closed room one sees into it. Nothing
//! hit is black. With `show_patches` each leaf is flat (nearest texel), so the grid shows.
//!
//! The caller pushes the hierarchy first ([`Hierarchy::push_pull_all`], which the solver's
//! `finish()` does): only pushed leaves hold the current `B`.
//!
//! PNG tone map: `v = srgb(clamp(L * 2^EV, 0, 1))` per channel, rounded to 8 bits, where
//! `srgb` is the IEC 61966-2-1 transfer function. A clamp, not a curve, so every value below
//! white keeps its ratio to the others (and a test can predict each byte); the light and
//! anything brighter than `2^-EV` saturate to white.

use crate::atlas::{Atlas, MAX_ATLAS_SIDE, MAX_ATLAS_TEXELS};
use crate::error::{Error, Result, Setting};
use crate::output::write_atomic;
use crate::radiosity::hierarchy::Hierarchy;
use crate::scene::{Camera, Rgb, Scene};
use crate::vk::view::{ViewTiming, VkView};
use crate::vk::Gpu;
use glam::{DMat4, DVec3, DVec4};
use std::path::Path;

/// What to render.
#[derive(Clone, Debug)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    /// `None`: the scene's camera, else [`default_camera`].
    pub camera: Option<Camera>,
    /// Flat patches (nearest texel) instead of the bilinear reconstruction.
    pub show_patches: bool,
    /// Ambient radiosity added as `rho * ambient` to every patch (see [`ambient_term`]);
    /// `None`, the default, shows the solution as it is.
    pub ambient: Option<Rgb>,
    /// Samples per pixel along each axis: the image is rasterised `supersample` times larger
    /// and each pixel is the mean of its `supersample^2` samples (a box filter, as a path
    /// tracer's pixel averages its jittered paths). 1: one sample at each pixel's centre.
    pub supersample: u32,
}

impl RenderSettings {
    /// Default image width and height in pixels.
    pub const DEFAULT_SIZE: u32 = 512;
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            width: Self::DEFAULT_SIZE,
            height: Self::DEFAULT_SIZE,
            camera: None,
            show_patches: false,
            ambient: None,
            supersample: 1,
        }
    }
}

/// A rendered image: linear radiance (`B / pi`, W/(m^2 sr) per channel), row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub radiance: Vec<[f32; 3]>,
}

impl Image {
    /// The pixel in column `x`, row `y` (row 0 at the top).
    pub fn pixel(&self, x: u32, y: u32) -> [f32; 3] {
        self.radiance[(y * self.width + x) as usize]
    }
}

/// A camera that frames the scene's bounds: the bounding sphere fills the vertical field of
/// view of 45 degrees, seen from the +x, +y, +z side with +y up (the scenes' convention).
pub fn default_camera(scene: &Scene) -> Camera {
    let (lo, hi) = scene.bounds();
    let (centre, radius) = if lo.is_finite() && hi.is_finite() {
        (
            0.5 * (lo + hi),
            (0.5 * (hi - lo).length()).max(f64::MIN_POSITIVE),
        )
    } else {
        (DVec3::ZERO, 1.0)
    };
    let fov_y_deg: f64 = 45.0;
    let distance = radius / (0.5 * fov_y_deg).to_radians().sin();
    let dir = DVec3::new(0.6, 0.5, 1.0).normalize();
    Camera {
        eye: centre + distance * dir,
        target: centre,
        up: DVec3::Y,
        fov_y_deg,
    }
}

/// The camera a view of `scene` uses: `camera` when given, else the scene's `.camera` file's,
/// else [`default_camera`].
pub fn camera_for(scene: &Scene, camera: Option<Camera>) -> Camera {
    camera
        .or(scene.camera)
        .unwrap_or_else(|| default_camera(scene))
}

/// The camera's orthonormal frame `(right, up, forward)`, after checking it.
pub fn camera_frame(c: &Camera) -> Result<(DVec3, DVec3, DVec3)> {
    let finite =
        c.eye.is_finite() && c.target.is_finite() && c.up.is_finite() && c.fov_y_deg.is_finite();
    if !finite {
        return Err(Error::setting(
            Setting::Camera,
            format!("{c:?} is not finite"),
        ));
    }
    if !(c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) {
        return Err(Error::setting(
            Setting::Camera,
            format!("field of view {} must be in (0, 180) degrees", c.fov_y_deg),
        ));
    }
    let forward = c.target - c.eye;
    if forward.length() <= 0.0 {
        return Err(Error::setting(Setting::Camera, "eye and target coincide"));
    }
    let forward = forward.normalize();
    let right = forward.cross(c.up);
    if right.length() <= 1e-9 * c.up.length() || c.up.length() == 0.0 {
        return Err(Error::setting(
            Setting::Camera,
            "up is zero or parallel to the view direction",
        ));
    }
    let right = right.normalize();
    Ok((right, right.cross(forward), forward))
}

/// World-to-clip matrix of `camera` for positions fed relative to `origin`: reversed-Z with an
/// infinite far plane (`z_ndc = near / w`, test `GREATER`), the project's convention, and the
/// camera's up at the top of the image (NDC `y = -1` is row 0 in Vulkan).
pub fn view_projection(camera: &Camera, aspect: f64, origin: DVec3, near: f64) -> Result<DMat4> {
    let (right, up, forward) = camera_frame(camera)?;
    let t = (0.5 * camera.fov_y_deg).to_radians().tan();
    let eye = camera.eye - origin;
    let row = |v: DVec3, s: f64| DVec4::new(s * v.x, s * v.y, s * v.z, -s * v.dot(eye));
    let rows = [
        row(right, 1.0 / (t * aspect)),
        row(up, -1.0 / t),
        DVec4::new(0.0, 0.0, 0.0, near),
        row(forward, 1.0),
    ];
    Ok(DMat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose())
}

/// The unshot power shown as light, after Cohen et al. 1988: `R * sum(A dB) / sum(A)` with the
/// interreflection factor `R = 1 / (1 - rho_avg)` of the area-weighted mean reflectance.
/// Rendering adds `rho * ambient` to each patch. Pending `dI` counts as unshot.
pub fn ambient_term(scene: &Scene, hierarchy: &Hierarchy) -> Rgb {
    let mut area = 0.0;
    let mut rho_area = [0.0; 3];
    let mut unshot = [0.0; 3];
    for (p, poly) in scene.polygons.iter().enumerate() {
        area += poly.area;
        let u = hierarchy.polygon_unshot_power(p);
        for k in 0..3 {
            rho_area[k] += poly.reflectance[k] * poly.area;
            unshot[k] += u[k];
        }
    }
    if area <= 0.0 {
        return [0.0; 3];
    }
    std::array::from_fn(|k| {
        let rho = (rho_area[k] / area).min(1.0 - 1e-9);
        unshot[k] / area / (1.0 - rho)
    })
}

/// Renders repeatedly from one camera: the atlas layout, pipeline and attachments are built
/// once, each [`Renderer::render`] uploads the hierarchy's current radiosity and draws.
pub struct Renderer {
    view: VkView,
    atlas: Atlas,
    settings: RenderSettings,
    camera: Camera,
    view_proj: DMat4,
    /// What `view_proj` was built with, for [`Renderer::set_camera`].
    origin: DVec3,
    near: f64,
    texels: Vec<[f32; 4]>,
}

impl Renderer {
    pub fn new(
        gpu: &Gpu,
        scene: &Scene,
        hierarchy: &Hierarchy,
        s: &RenderSettings,
    ) -> Result<Renderer> {
        if s.width == 0 || s.height == 0 {
            return Err(Error::setting(
                Setting::ImageSize,
                format!("image {}x{} must be at least 1x1", s.width, s.height),
            ));
        }
        let max = gpu.limits().max_image_dimension2_d;
        let k = s.supersample;
        if k == 0 || u64::from(s.width.max(s.height)) * u64::from(k) > u64::from(max) {
            return Err(Error::setting(
                Setting::ImageSize,
                format!(
                    "image {}x{} at {k}x{k} samples a pixel: the supersample must be at least 1 \
                     and the rasterised image at most {max} pixels a side",
                    s.width, s.height
                ),
            ));
        }
        if hierarchy.polygon_count() != scene.polygons.len() {
            return Err(Error::Mismatch(format!(
                "the hierarchy has {} polygons, the scene {}",
                hierarchy.polygon_count(),
                scene.polygons.len()
            )));
        }
        if let Some(a) = s.ambient {
            if !a.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(Error::setting(
                    Setting::Ambient,
                    format!("{a:?} must be finite and >= 0"),
                ));
            }
        }
        let camera = camera_for(scene, s.camera);
        let (lo, hi) = scene.bounds();
        let origin = if lo.is_finite() && hi.is_finite() {
            0.5 * (lo + hi)
        } else {
            DVec3::ZERO
        };
        let diag = scene.diagonal();
        let diag = if diag.is_finite() && diag > 0.0 {
            diag
        } else {
            1.0
        };
        // Nearer than 1e-4 of the scene is clipped; reversed-Z keeps depth precise beyond it.
        let near = 1e-4 * diag;
        let view_proj = view_projection(
            &camera,
            f64::from(s.width) / f64::from(s.height),
            origin,
            near,
        )?;
        let side = gpu.limits().max_image_dimension2_d.min(MAX_ATLAS_SIDE);
        let depths: Vec<u8> = (0..hierarchy.polygon_count())
            .map(|p| hierarchy.depth(p))
            .collect();
        let atlas = Atlas::new(&depths, MAX_ATLAS_TEXELS, side)?;
        let mut texels = Vec::new();
        atlas.texels(scene, hierarchy, s.ambient, &mut texels);
        let view = VkView::new(
            gpu,
            scene,
            origin,
            &atlas,
            &texels,
            s.width * k,
            s.height * k,
        )?;
        Ok(Renderer {
            view,
            atlas,
            settings: s.clone(),
            camera,
            view_proj,
            origin,
            near,
            texels,
        })
    }

    /// Changes the camera of later renders (the viewer's orbit); an invalid camera is refused
    /// and the old one kept.
    pub fn set_camera(&mut self, camera: Camera) -> Result<()> {
        let aspect = f64::from(self.settings.width) / f64::from(self.settings.height);
        self.view_proj = view_projection(&camera, aspect, self.origin, self.near)?;
        self.camera = camera;
        Ok(())
    }

    /// The camera in use.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The atlas layout.
    pub fn atlas(&self) -> &Atlas {
        &self.atlas
    }

    /// GPU seconds of the last render: atlas upload, raster, copy to the host.
    pub fn timing(&self) -> ViewTiming {
        self.view.timing()
    }

    /// Changes the ambient term of later renders.
    pub fn set_ambient(&mut self, ambient: Option<Rgb>) {
        self.settings.ambient = ambient;
    }

    /// Renders the image from the atlas as last uploaded (by [`Renderer::new`] or
    /// [`Renderer::render`]): more views of a hierarchy that has not changed since, without
    /// filling and uploading the atlas again.
    pub fn render_uploaded(&mut self) -> Result<Image> {
        let pixels = self
            .view
            .render(self.view_proj.as_mat4(), self.settings.show_patches)?;
        let (w, h, k) = (
            self.settings.width as usize,
            self.settings.height as usize,
            self.settings.supersample as usize,
        );
        Ok(Image {
            width: self.settings.width,
            height: self.settings.height,
            // At one sample a pixel the filter copies each sample (exactly: f32 through f64).
            radiance: box_filter(pixels, w, h, k),
        })
    }

    /// Uploads the hierarchy's radiosity and renders the image.
    pub fn render(&mut self, scene: &Scene, hierarchy: &Hierarchy) -> Result<Image> {
        self.atlas
            .texels(scene, hierarchy, self.settings.ambient, &mut self.texels);
        self.view.upload(&self.texels)?;
        self.render_uploaded()
    }
}

/// Renders one image of `hierarchy`'s radiosity (see the module doc).
pub fn render_image(
    gpu: &Gpu,
    scene: &Scene,
    hierarchy: &Hierarchy,
    s: &RenderSettings,
) -> Result<Image> {
    // The atlas was filled by `new`; render without filling it twice.
    Renderer::new(gpu, scene, hierarchy, s)?.render_uploaded()
}

/// The `w x h` image whose pixels are the means of the `k x k` blocks of `samples` (row-major,
/// `w k` wide, RGBA; alpha dropped).
fn box_filter(samples: &[[f32; 4]], w: usize, h: usize, k: usize) -> Vec<[f32; 3]> {
    let (row, n) = (w * k, (k * k) as f64);
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let mut sum = [0.0f64; 3];
            for sy in 0..k {
                for sx in 0..k {
                    let p = samples[(y * k + sy) * row + x * k + sx];
                    for c in 0..3 {
                        sum[c] += f64::from(p[c]);
                    }
                }
            }
            out.push(sum.map(|v| (v / n) as f32));
        }
    }
    out
}

/// The output formats, by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Exr,
    Png,
}

/// The format `path`'s extension names (case-insensitive), or an output error.
pub fn format_of(path: &Path) -> Result<Format> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("exr") => Ok(Format::Exr),
        Some("png") => Ok(Format::Png),
        other => Err(Error::Output {
            path: path.to_path_buf(),
            msg: format!(
                "unknown image format {}; use .exr (linear radiance) or .png (sRGB)",
                other
                    .map(|e| format!("\".{e}\""))
                    .unwrap_or_else(|| "(no extension)".into())
            ),
        }),
    }
}

/// Checks, before any work, that `path` names a known image format and can be written
/// ([`crate::output::check_writable`]).
pub fn check_output_path(path: &Path) -> Result<()> {
    format_of(path)?;
    crate::output::check_writable(path)
}

/// The sRGB transfer function (IEC 61966-2-1) of a linear value in [0, 1].
pub fn srgb_encode(linear: f64) -> f64 {
    if linear <= 0.003_130_8 {
        12.92 * linear
    } else {
        1.055 * linear.powf(1.0 / 2.4) - 0.055
    }
}

/// The PNG byte of a linear radiance at exposure `ev` (the module doc's tone map).
pub fn tone_map(radiance: f32, exposure_ev: f64) -> u8 {
    let v = (f64::from(radiance) * exposure_ev.exp2()).clamp(0.0, 1.0);
    // NaN clamps to NaN; `as u8` saturates it to 0.
    (srgb_encode(v) * 255.0).round() as u8
}

/// Writes `img` by `path`'s extension: `.exr` holds the linear radiance as 32-bit float RGB
/// (exposure does not apply); `.png` 8-bit sRGB after exposure `2^exposure_ev` and the clamp
/// tone map. Written to a temporary name beside `path` and renamed, so no partial file.
pub fn write_image(path: &Path, img: &Image, exposure_ev: f64) -> Result<()> {
    let out_err = |msg: String| Error::Output {
        path: path.to_path_buf(),
        msg,
    };
    let pixels = img.width as usize * img.height as usize;
    if img.radiance.len() != pixels || pixels == 0 {
        return Err(out_err(format!(
            "image of {}x{} has {} pixels",
            img.width,
            img.height,
            img.radiance.len()
        )));
    }
    let bytes = match format_of(path)? {
        Format::Exr => {
            use exr::prelude::*;
            let w = img.width as usize;
            let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
                let p = img.radiance[y * w + x];
                (p[0], p[1], p[2])
            });
            let image = exr::image::Image::from_channels((w, img.height as usize), channels);
            let mut cursor = std::io::Cursor::new(Vec::new());
            image
                .write()
                .to_buffered(&mut cursor)
                .map_err(|e| out_err(format!("EXR: {e}")))?;
            cursor.into_inner()
        }
        Format::Png => {
            if !exposure_ev.is_finite() {
                return Err(Error::setting(
                    Setting::Exposure,
                    format!("{exposure_ev} must be finite"),
                ));
            }
            let data: Vec<u8> = img
                .radiance
                .iter()
                .flat_map(|p| p.map(|c| tone_map(c, exposure_ev)))
                .collect();
            let mut bytes = Vec::new();
            {
                let mut enc = png::Encoder::new(&mut bytes, img.width, img.height);
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
                enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
                let mut writer = enc
                    .write_header()
                    .map_err(|e| out_err(format!("PNG: {e}")))?;
                writer
                    .write_image_data(&data)
                    .map_err(|e| out_err(format!("PNG: {e}")))?;
                writer.finish().map_err(|e| out_err(format!("PNG: {e}")))?;
            }
            bytes
        }
    };
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tone_map_is_the_srgb_clamp() {
        assert_eq!(tone_map(0.0, 0.0), 0);
        assert_eq!(tone_map(1.0, 0.0), 255);
        assert_eq!(tone_map(7.0, 0.0), 255);
        assert_eq!(tone_map(-1.0, 0.0), 0);
        assert_eq!(tone_map(f32::NAN, 0.0), 0);
        // 0.5 linear is 0.7354 in sRGB: 187.5 rounds to 188.
        assert_eq!(tone_map(0.5, 0.0), 188);
        assert_eq!(tone_map(0.25, 1.0), 188);
        assert!((srgb_encode(0.003_130_8) - 0.040_45).abs() < 1e-4);
    }

    #[test]
    fn projection_puts_the_target_at_the_centre_and_up_at_the_top() {
        let c = Camera {
            eye: DVec3::new(1.0, 2.0, 3.0),
            target: DVec3::new(1.0, 2.0, 0.0),
            up: DVec3::Y,
            fov_y_deg: 90.0,
        };
        let origin = DVec3::new(0.5, 0.5, 0.5);
        let m = view_projection(&c, 2.0, origin, 0.01).unwrap();
        let ndc = |p: DVec3| {
            let q = m * (p - origin).extend(1.0);
            DVec3::new(q.x / q.w, q.y / q.w, q.z / q.w)
        };
        let t = ndc(c.target);
        assert!(t.x.abs() < 1e-12 && t.y.abs() < 1e-12);
        assert!((t.z - 0.01 / 3.0).abs() < 1e-12);
        // 45 degrees up is the top edge (NDC y = -1); 2 * 45 degrees right... at aspect 2.
        let top = ndc(DVec3::new(1.0, 2.0 + 3.0, 0.0));
        assert!((top.y + 1.0).abs() < 1e-12, "{top}");
        let right = ndc(DVec3::new(1.0 + 6.0, 2.0, 0.0));
        assert!((right.x - 1.0).abs() < 1e-12, "{right}");
        assert!(camera_frame(&Camera { up: DVec3::Z, ..c }).is_err());
        assert!(camera_frame(&Camera {
            fov_y_deg: 180.0,
            ..c
        })
        .is_err());
    }

    #[test]
    fn unknown_extensions_are_refused() {
        assert_eq!(format_of(Path::new("a.EXR")).unwrap(), Format::Exr);
        assert_eq!(format_of(Path::new("a/b.png")).unwrap(), Format::Png);
        assert!(matches!(
            format_of(Path::new("a.jpg")),
            Err(Error::Output { .. })
        ));
        assert!(matches!(
            format_of(Path::new("a")),
            Err(Error::Output { .. })
        ));
    }
}

#[cfg(test)]
mod supersample_tests {
    use super::box_filter;

    /// Each output pixel is the mean of its own k x k block, channel by channel, alpha dropped.
    #[test]
    fn the_box_filter_averages_each_block() {
        // 2 x 1 pixels of 2 x 2 samples: a row-major 4 x 2 grid.
        let s = |v: f32| [v, 2.0 * v, -v, 9.0];
        let samples = [
            s(1.0),
            s(3.0),
            s(10.0),
            s(10.0),
            s(5.0),
            s(7.0),
            s(10.0),
            s(30.0),
        ];
        let out = box_filter(&samples, 2, 1, 2);
        assert_eq!(out, vec![[4.0, 8.0, -4.0], [15.0, 30.0, -15.0]]);
        assert_eq!(box_filter(&samples, 4, 2, 1)[5], [7.0, 14.0, -7.0]);
    }
}
