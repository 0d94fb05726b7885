//! The camera pass: every polygon drawn once into a `width x height` RGBA32F colour attachment
//! (plus D32 depth, reversed-Z) in one render pass, then one `vkCmdCopyImageToBuffer` into the
//! persistently mapped [`Staging`] buffer, one fence wait per image.
//!
//! The scene is uploaded once: its triangles in one vertex buffer (positions relative to the
//! scene's centre, plus the polygon index) and, per polygon, its corners, normal and atlas tile
//! in a storage buffer. The fragment shader inverts the polygon's bilinear map to get `(u, v)`
//! and reconstructs the radiance from four `texelFetch`es of the polygon's tile, weighted in
//! f32: exact on every device, where hardware filtering of RGBA32F is an optional format
//! feature and its sub-texel weights may have as few as 4 bits. The atlas (radiance per node)
//! is re-uploaded by [`VkView::upload`] through a host-visible buffer kept for the view's life.
//!
//! Back faces are culled (surfaces are one-sided); the background is 0.

use super::commands::Commands;
use super::memory::{Buffer, Image, Staging};
use super::mesh::{corners_relative, Mesh};
use super::pipeline::{DepthMode, GraphicsPipeline, GraphicsPipelineDesc};
use super::sampler::NearestSampler;
use super::target::{read_rgba32f, ColorDepthTarget, TargetDesc};
use super::timer::Timer;
use super::transfer::{color_region, upload_image_levels, ImageUse};
use super::Gpu;
use crate::atlas::Atlas;
use crate::error::{Error, Result};
use crate::scene::Scene;
use ash::vk;
use glam::{DVec3, Mat4};
use gpu_allocator::MemoryLocation;

const COLOR_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;
const ATLAS_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;
const SCOPE_UPLOAD: u32 = 0;
const SCOPE_RASTER: u32 = 1;
const SCOPE_COPY: u32 = 2;

static VERT_SPV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/view.vert.spv"));
static FRAG_SPV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/view.frag.spv"));

/// One polygon as the fragment shader reads it (std430).
#[repr(C)]
#[derive(Clone, Copy)]
struct PolyGpu {
    corners: [[f32; 4]; 4],
    normal: [f32; 4],
    /// Tile origin x, y and size in texels.
    tile: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Push {
    view_proj: [f32; 16],
    show_patches: u32,
}

/// GPU seconds of the last image, from timestamps.
#[derive(Clone, Copy, Debug, Default)]
pub struct ViewTiming {
    pub upload_s: f64,
    pub raster_s: f64,
    pub readback_s: f64,
}

/// Owns every Vulkan object of the pass.
pub struct VkView {
    gpu: Gpu,
    width: u32,
    height: u32,
    /// An upload waits for this to record its copy into the next submission.
    upload_pending: bool,
    atlas_initialised: bool,
    // Dropped in this order once `Drop` has waited for the device: the command buffer, the
    // pipeline and its descriptor set, the target, then the resources they use.
    commands: Commands,
    pipeline: GraphicsPipeline,
    target: ColorDepthTarget,
    mesh: Mesh,
    _polys: Buffer,
    upload: Buffer,
    atlas: Image,
    atlas_extent: vk::Extent2D,
    staging: Staging,
    timer: Timer,
    timing: ViewTiming,
    _sampler: NearestSampler,
}

impl VkView {
    /// The pass for `scene` (positions relative to `origin`), with `atlas`'s layout and initial
    /// contents `texels` (`atlas.width * atlas.height` RGBA radiance values, row-major).
    pub fn new(
        gpu: &Gpu,
        scene: &Scene,
        origin: DVec3,
        atlas: &Atlas,
        texels: &[[f32; 4]],
        width: u32,
        height: u32,
    ) -> Result<VkView> {
        let l = gpu.limits();
        let (max_w, max_h) = (
            l.max_framebuffer_width.min(l.max_image_dimension2_d),
            l.max_framebuffer_height.min(l.max_image_dimension2_d),
        );
        if width == 0 || height == 0 || width > max_w || height > max_h {
            return Err(Error::DeviceLimit(format!(
                "a {width}x{height} image: this device renders 1x1 to {max_w}x{max_h}"
            )));
        }
        if atlas.tiles.len() != scene.polygons.len() {
            return Err(Error::Mismatch(format!(
                "{} atlas tiles for {} polygons",
                atlas.tiles.len(),
                scene.polygons.len()
            )));
        }
        let mesh = Mesh::new(gpu, "view vertices", scene, origin)?;
        let mut polys: Vec<PolyGpu> = scene
            .polygons
            .iter()
            .zip(&atlas.tiles)
            .map(|(p, tile)| PolyGpu {
                corners: corners_relative(p, origin),
                normal: [p.normal.x as f32, p.normal.y as f32, p.normal.z as f32, 0.0],
                tile: [tile.x, tile.y, tile.size(), 0],
            })
            .collect();
        if polys.is_empty() {
            // A storage buffer may not be empty; nothing reads this one.
            polys.push(PolyGpu {
                corners: [[0.0; 4]; 4],
                normal: [0.0; 4],
                tile: [0; 4],
            });
        }
        let poly_buf = Buffer::with_data(
            gpu,
            "view polygons",
            &polys,
            vk::BufferUsageFlags::STORAGE_BUFFER,
        )?;
        let atlas_extent = vk::Extent2D {
            width: atlas.width,
            height: atlas.height,
        };
        let atlas_bytes = u64::from(atlas.width) * u64::from(atlas.height) * 16;
        let upload = Buffer::new(
            gpu,
            "view atlas upload",
            atlas_bytes,
            vk::BufferUsageFlags::TRANSFER_SRC,
            MemoryLocation::CpuToGpu,
        )?;
        let atlas_image = Image::new(
            gpu,
            "view atlas",
            ATLAS_FORMAT,
            atlas_extent,
            1,
            vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            vk::ImageAspectFlags::COLOR,
        )?;
        let target = ColorDepthTarget::new(
            gpu,
            &TargetDesc {
                color_what: "view colour",
                depth_what: "view depth",
                color_format: COLOR_FORMAT,
                extent: vk::Extent2D { width, height },
            },
        )?;
        let staging = Staging::new(gpu, u64::from(width) * u64::from(height) * 16)?;
        let timer = Timer::new(gpu, 3)?;
        let sampler = NearestSampler::new(gpu, 0.0, 0.0)?;
        let pipeline = GraphicsPipeline::new(
            gpu,
            target.render_pass,
            &GraphicsPipelineDesc {
                what: "camera view",
                vert_spv: VERT_SPV,
                frag_spv: Some(FRAG_SPV),
                frag_constants: &[],
                push_size: std::mem::size_of::<Push>() as u32,
                // Corners run counter-clockwise seen from the front, and the projection keeps
                // the camera's up at the top of the image, so a front face is counter-clockwise
                // on screen.
                cull_mode: vk::CullModeFlags::BACK,
                depth: DepthMode::Nearest,
                sampled: (atlas_image.view, sampler.raw),
                storage: &[poly_buf.raw],
                texel: &[],
            },
        )?;
        let commands = Commands::new(gpu)?;
        let mut this = VkView {
            gpu: gpu.clone(),
            width,
            height,
            upload_pending: false,
            atlas_initialised: false,
            commands,
            pipeline,
            target,
            mesh,
            _polys: poly_buf,
            upload,
            atlas: atlas_image,
            atlas_extent,
            staging,
            timer,
            timing: ViewTiming::default(),
            _sampler: sampler,
        };
        this.upload(texels)?;
        Ok(this)
    }

    /// Sets the atlas contents for the next [`VkView::render`] (copied in its submission).
    pub fn upload(&mut self, texels: &[[f32; 4]]) -> Result<()> {
        let expected = self.atlas_extent.width as usize * self.atlas_extent.height as usize;
        if texels.len() != expected {
            return Err(Error::Memory {
                what: "view atlas upload",
                msg: format!("{} texels for a {expected}-texel atlas", texels.len()),
            });
        }
        // The previous submission was waited on, so the upload buffer is free to overwrite.
        self.upload.write(texels)?;
        self.upload_pending = true;
        Ok(())
    }

    /// Draws the scene with `view_proj` (world-to-clip, positions relative to the origin given
    /// to `new`) and returns `width * height` RGBA32F pixels, row 0 at the top.
    pub fn render(&mut self, view_proj: Mat4, show_patches: bool) -> Result<&[[f32; 4]]> {
        if !self.upload_pending && !self.atlas_initialised {
            return Err(Error::Memory {
                what: "view atlas",
                msg: "render before any upload".into(),
            });
        }
        self.record(view_proj, show_patches)?;
        self.commands.submit_and_wait()?;
        if self.upload_pending {
            self.upload_pending = false;
            self.atlas_initialised = true;
        }
        let scopes = self.timer.read()?;
        self.timing = ViewTiming {
            upload_s: scopes[SCOPE_UPLOAD as usize],
            raster_s: scopes[SCOPE_RASTER as usize],
            readback_s: scopes[SCOPE_COPY as usize],
        };
        read_rgba32f(&self.staging, self.width as usize * self.height as usize)
    }

    /// GPU times of the last [`VkView::render`].
    pub fn timing(&self) -> ViewTiming {
        self.timing
    }

    /// Records the atlas upload when one is pending, the pass, and the copy to staging.
    fn record(&self, view_proj: Mat4, show_patches: bool) -> Result<()> {
        let d = &self.gpu.device;
        let extent = vk::Extent2D {
            width: self.width,
            height: self.height,
        };
        let cmd = self.commands.begin()?;
        self.timer.reset(cmd);
        self.timer.begin(cmd, SCOPE_UPLOAD);
        if self.upload_pending {
            // The previous submission's fragment reads finished at its fence; the old
            // contents are discarded on the first upload.
            let from = if self.atlas_initialised {
                ImageUse::FRAGMENT_SAMPLED
            } else {
                ImageUse::UNDEFINED
            };
            let region = [color_region(0, self.atlas_extent)];
            upload_image_levels(d, cmd, &self.atlas, self.upload.raw, &region, from);
        }
        self.timer.end(cmd, SCOPE_UPLOAD);
        self.timer.begin(cmd, SCOPE_RASTER);
        self.target.begin_pass(cmd, extent);
        self.pipeline.bind(cmd);
        unsafe { d.cmd_bind_vertex_buffers(cmd, 0, &[self.mesh.buffer.raw], &[0]) };
        self.pipeline.set_viewport(
            cmd,
            vk::Rect2D {
                offset: vk::Offset2D::default(),
                extent,
            },
        );
        let push = Push {
            view_proj: view_proj.to_cols_array(),
            show_patches: u32::from(show_patches),
        };
        self.pipeline.push(cmd, &push);
        if self.mesh.vertex_count > 0 {
            unsafe { d.cmd_draw(cmd, self.mesh.vertex_count, 1, 0, 0) };
        }
        self.target.end_pass(cmd);
        self.timer.end(cmd, SCOPE_RASTER);
        self.timer.begin(cmd, SCOPE_COPY);
        self.target.record_readback(cmd, extent, &self.staging);
        self.timer.end(cmd, SCOPE_COPY);
        self.commands.end()
    }
}

impl Drop for VkView {
    fn drop(&mut self) {
        // Nothing is in flight: every submission was waited on. Wait anyway in case a wait
        // failed part-way; the fields are destroyed after this.
        let _ = unsafe { self.gpu.device.device_wait_idle() };
    }
}
