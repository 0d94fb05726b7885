//! The hemicube pass on Vulkan: all five faces into five viewports of ONE `3R x R` RGBA32F
//! colour attachment (plus D32 depth) in one render pass, one `vkCmdCopyImageToBuffer` into
//! the persistently mapped [`Staging`] buffer, one fence wait per shot, GPU timestamps around
//! the raster and around the copy. A batch of shots goes into `3R x R` tiles of the one
//! attachment (at least [`BATCH_SIDE`] high, three times as wide) in one render pass, one copy
//! and one submission; two slots of command buffer, index lists, staging buffer and
//! timestamps let one batch be in flight ([`Hemicube::submit_batch`]) while shots are drawn
//! alone in the other.
//!
//! With [`HemicubeDesc::depth_prepass`] (the default) a shot at resolution
//! [`PREPASS_FROM`] or more draws the five faces twice in the pass's one subpass: first depth
//! only (no fragment shader, `GREATER` with writes), then with the analytic shader, depth
//! `EQUAL` and no writes, so each visible pixel runs the expensive shader once instead of once
//! per rasterised fragment. Below it the pass is drawn once: on lavapipe the second draw of
//! the geometry costs more than the overdraw it saves there (measured in docs/results.md).
//! Draws in one subpass see the depth earlier draws wrote (rasterisation order), so no dependency or second subpass is
//! needed. The pixels are the single pass's bit for bit: both draws use the same vertex shader
//! (`invariant gl_Position`), viewports and index list, and the colour draw takes the triangles
//! in reverse order, because among fragments tied at the nearest depth `GREATER` keeps the
//! first drawn and `EQUAL` the last (hall columns standing on the floor tie).
//!
//! The scene is uploaded once: the triangles of its draw units ([`Scene::draw_units`]: a
//! polygon the loader cut into strips is drawn whole, its outline as loaded) in one vertex
//! buffer (positions relative to the scene's centre, plus the unit index); the polygons'
//! corners, normals and depths and the units' outlines and pieces in one buffer the fragment
//! shader reads as a uniform texel buffer (RGBA32F texels: lavapipe gathers texel fetches in
//! vector code, storage-buffer reads lane by lane); and the shared ID texture. A unit's
//! fragment finds its piece from where it falls along the cut, so the pixels name the pieces
//! as if each were drawn alone, while the rasteriser sets up the loaded polygon's two
//! triangles instead of every piece's (and every stitched neighbour's fan): the cost of a
//! shot on lavapipe is mostly that geometry.

use super::commands::Commands;
use super::id_texture::IdTexture;
use super::memory::{Buffer, Staging, TexelView};
use super::mesh::{corners_relative, relative, Mesh};
use super::pipeline::{DepthMode, GraphicsPipeline, GraphicsPipelineDesc};
use super::target::{read_rgba32f, ColorDepthTarget, TargetDesc};
use super::timer::Timer;
use super::Gpu;
use crate::error::{Error, Result, Setting};
use crate::radiosity::cull::Culling;
use crate::radiosity::hemicube::{
    face_matrix, pixel_count, viewport, Hemicube, Readback, RenderTiming, Shot,
};
use crate::scene::Scene;
use ash::vk;
use glam::{DVec3, Mat4};
use std::time::Instant;

const COLOR_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;

/// The smallest resolution at which a shot draws the depth pre-pass (when it is on). On
/// lavapipe, the room and the hall at fixed R, 100 shots, one pass against pre-pass: raster
/// 0.84x / 0.67x at R 96, 0.94x / 0.86x at 128, 0.99x / 0.96x at 192, 1.06x / 1.02x at 256.
pub const PREPASS_FROM: u32 = 192;
/// The smallest side of the attachment ([`VkHemicube::batch_capacity`]): 16 tiles at R 64.
pub const BATCH_SIDE: u32 = 256;
const SCOPE_RASTER: u32 = 0;
const SCOPE_COPY: u32 = 1;

static VERT_SPV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/hemicube.vert.spv"));
static FRAG_SPV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/hemicube.frag.spv"));
static FLOOR_FRAG_SPV: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/hemicube_floor.frag.spv"));

/// Creation parameters of the hemicube pass.
#[derive(Clone, Debug)]
pub struct HemicubeDesc {
    /// Largest resolution R any shot may ask for (even).
    pub max_res: u32,
    /// Finest node level of the shared ID texture.
    pub texture_levels: u8,
    /// Per polygon: its depth (finest level).
    pub depths: Vec<u8>,
    /// Sampler LOD bias: positive picks coarser nodes.
    pub lod_bias: f32,
    /// Near receivers finer ([`crate::radiosity::solver::SolveSettings::near_receiver`]).
    pub near_receiver: f32,
    /// Use the paper's acos table in the shader.
    pub acos_table: bool,
    /// The table's scale (radians per unit) and 16-bit entries, when `acos_table`.
    pub acos_entries: Vec<u16>,
    pub acos_scale: f32,
    /// Use the trivial ID-only fragment shader: the pass's timing floor (results meaningless).
    pub floor_shader: bool,
    /// Draw depth first, then shade only the fragments at the nearest depth, in shots at
    /// [`PREPASS_FROM`] or more: the same pixels, each visible pixel shaded once. Ignored with
    /// `floor_shader`, which stays one pass (its shader costs less than a pre-pass).
    pub depth_prepass: bool,
}

/// One polygon as the fragment shader reads it: five RGBA32F texels.
struct PolyGpu {
    corners: [[f32; 4]; 4],
    normal_depth: [f32; 4],
}

/// One draw unit ([`crate::scene::DrawUnit`]) as the fragment shader reads it: six RGBA32F
/// texels, the outline's corners and normal, then its first polygon, its piece count and
/// whether the pieces run along `u` (1) or `v` (0).
struct UnitGpu {
    corners: [[f32; 4]; 4],
    normal: [f32; 4],
    pieces: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Push {
    view_proj: [f32; 16],
    shooter: [[f32; 4]; 4],
}

/// One shot of a submission: its tile's top-left corner in the attachment and, per face, its
/// index range.
struct Tile<'a> {
    shot: &'a Shot,
    origin: (u32, u32),
    ranges: [(u32, u32); 5],
}

/// Owns every Vulkan object of the pass.
pub struct VkHemicube {
    gpu: Gpu,
    origin: DVec3,
    near: f64,
    clip_offset: f64,
    max_res: u32,
    /// The attachment is `3 side x side` ([`BATCH_SIDE`] at least).
    side: u32,
    // Dropped in this order once `Drop` has waited for the device: the slots (command buffers,
    // index lists, staging, timers), the pipelines and their descriptor sets, the target, then
    // the resources they use.
    /// Two sets of what one submission writes: a shot drawn alone uses the slot not in flight
    /// while a batch drawn ahead is ([`Hemicube::submit_batch`]).
    slots: [Slot; 2],
    /// The slot of the batch in flight, its shot count and resolution.
    in_flight: Option<(usize, usize, u32)>,
    /// The one-pass pipeline (`DepthMode::Nearest`).
    pipeline: GraphicsPipeline,
    /// The depth-only pre-pass and the colour pass drawn after it (`DepthMode::Equal`).
    prepass: Option<(GraphicsPipeline, GraphicsPipeline)>,
    /// Shots at this resolution or more draw the pre-pass (when there is one).
    prepass_from: u32,
    target: ColorDepthTarget,
    /// The draw units' triangles ([`crate::scene::Scene::draw_units`]).
    mesh: Mesh,
    /// Per polygon: the unit that draws it.
    unit_of: Vec<u32>,
    _poly_view: TexelView,
    _polys: Buffer,
    _acos: Buffer,
    _texture: IdTexture,
}

/// What one submission records, writes and reads: its command buffer and fence, its index
/// lists, its staging buffer and its timestamps.
struct Slot {
    commands: Commands,
    /// Per-shot index lists of the polygons drawn (host-visible, rewritten, grown on demand):
    /// per face the polygons that can reach it, or one list for all faces. Where a shot draws
    /// the pre-pass each list is followed by its triangles in reverse order, for the colour
    /// draw.
    indices: Buffer,
    /// Per face of a shot drawn alone: the first index and the count of its list (count 0:
    /// not drawn).
    ranges: [(u32, u32); 5],
    staging: Staging,
    timer: Timer,
}

impl Slot {
    fn new(gpu: &Gpu, side: u32, index_bytes: u64) -> Result<Slot> {
        Ok(Slot {
            commands: Commands::new(gpu)?,
            indices: Buffer::new(
                gpu,
                "hemicube indices",
                index_bytes,
                vk::BufferUsageFlags::INDEX_BUFFER,
                gpu_allocator::MemoryLocation::CpuToGpu,
            )?,
            ranges: [(0, 0); 5],
            staging: Staging::new(gpu, (pixel_count(side) * 16) as u64)?,
            timer: Timer::new(gpu, 2)?,
        })
    }
}

impl VkHemicube {
    /// Levels of the ID texture this pass allocated (its finest node level).
    pub fn texture_levels(&self) -> u8 {
        self._texture.levels
    }

    pub fn new(gpu: &Gpu, scene: &Scene, desc: &HemicubeDesc) -> Result<VkHemicube> {
        let max_res = desc.max_res;
        if max_res < 2 || !max_res.is_multiple_of(2) {
            return Err(Error::setting(
                Setting::MaxRes,
                format!("resolution {max_res} must be even and at least 2"),
            ));
        }
        let limit = gpu
            .limits()
            .max_framebuffer_width
            .min(gpu.limits().max_image_dimension2_d);
        if 3 * max_res > limit {
            return Err(Error::DeviceLimit(format!(
                "a hemicube of resolution {max_res} needs a {}x{max_res} attachment; this device allows {limit} (a largest resolution of {} or less fits)",
                3 * max_res,
                (limit / 3) & !1
            )));
        }
        // The attachment's side: the largest resolution's, and at least BATCH_SIDE's (3 MiB
        // of colour), so batches of small shots tile it even when every shot is small.
        let side = max_res.max(BATCH_SIDE.min((limit / 3) & !1));
        let (lo, hi) = scene.bounds();
        let origin = 0.5 * (lo + hi);
        let diag = (hi - lo).length().max(f64::MIN_POSITIVE);
        let units = scene.draw_units();
        let mesh = Mesh::units(gpu, "hemicube vertices", &units, origin)?;
        let unit_of = scene.unit_of_polygons(&units);
        let polys: Vec<PolyGpu> = scene
            .polygons
            .iter()
            .enumerate()
            .map(|(i, p)| PolyGpu {
                corners: corners_relative(p, origin),
                normal_depth: [
                    p.normal.x as f32,
                    p.normal.y as f32,
                    p.normal.z as f32,
                    f32::from(desc.depths.get(i).copied().unwrap_or(0)),
                ],
            })
            .collect();
        // Each unit's outline, then where its pieces are. The shader reads the indices as
        // floats, exact below 2^24.
        let unit_records = units.iter().map(|u| UnitGpu {
            corners: corners_relative(&u.outline, origin),
            normal: [
                u.outline.normal.x as f32,
                u.outline.normal.y as f32,
                u.outline.normal.z as f32,
                0.0,
            ],
            pieces: [
                u.first as f32,
                u.count as f32,
                if u.along_u { 1.0 } else { 0.0 },
                0.0,
            ],
        });
        // Read by the fragment shader as RGBA32F texels (binding 2), five per polygon, then six
        // per unit from `5 * polygons`: a texel fetch is gathered in vector code on lavapipe,
        // a storage-buffer read per lane is not.
        let texels = 5 * polys.len() as u64 + 6 * units.len().max(1) as u64;
        let limit = u64::from(gpu.limits().max_texel_buffer_elements);
        if polys.len() >= 1 << 24 {
            return Err(Error::DeviceLimit(format!(
                "{} polygons: the hemicube pass names at most 2^24 (its records hold polygon indices as f32)",
                polys.len()
            )));
        }
        if texels > limit {
            return Err(Error::DeviceLimit(format!(
                "{} polygons need {texels} texels of polygon records; the hemicube pass holds {limit} on this device (about {} polygons)",
                polys.len(),
                limit / 11
            )));
        }
        let mut records: Vec<[f32; 4]> = Vec::with_capacity(texels as usize);
        for p in &polys {
            records.extend(p.corners);
            records.push(p.normal_depth);
        }
        for u in unit_records {
            records.extend(u.corners);
            records.push(u.normal);
            records.push(u.pieces);
        }
        let unit_base = 5 * polys.len() as u32;
        let poly_buf = Buffer::with_data(
            gpu,
            "hemicube polygons",
            &records,
            vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER,
        )?;
        let poly_view = TexelView::new(gpu, &poly_buf, vk::Format::R32G32B32A32_SFLOAT)?;
        // The table buffer: f32 scale then the u16 entries packed two per u32.
        let mut acos_words = vec![desc.acos_scale.to_bits()];
        let entries = if desc.acos_entries.is_empty() {
            &[0u16][..]
        } else {
            &desc.acos_entries[..]
        };
        for pair in entries.chunks(2) {
            acos_words.push(u32::from(pair[0]) | (u32::from(*pair.get(1).unwrap_or(&0)) << 16));
        }
        let acos_buf = Buffer::with_data(
            gpu,
            "acos table",
            &acos_words,
            vk::BufferUsageFlags::STORAGE_BUFFER,
        )?;
        let texture = IdTexture::new(gpu, desc.texture_levels, desc.lod_bias)?;
        let target = ColorDepthTarget::new(
            gpu,
            &TargetDesc {
                color_what: "hemicube colour",
                depth_what: "hemicube depth",
                color_format: COLOR_FORMAT,
                extent: vk::Extent2D {
                    width: 3 * side,
                    height: side,
                },
            },
        )?;
        let prepass = desc.depth_prepass && !desc.floor_shader;
        let index_bytes = 4 * u64::from(mesh.vertex_count.max(1)) * if prepass { 2 } else { 1 };
        let slots = [
            Slot::new(gpu, side, index_bytes)?,
            Slot::new(gpu, side, index_bytes)?,
        ];
        let shaded = |what: &'static str, depth: DepthMode| {
            GraphicsPipeline::new(
                gpu,
                target.render_pass,
                &GraphicsPipelineDesc {
                    what,
                    vert_spv: VERT_SPV,
                    frag_spv: Some(if desc.floor_shader {
                        FLOOR_FRAG_SPV
                    } else {
                        FRAG_SPV
                    }),
                    frag_constants: &[
                        u32::from(desc.acos_table),
                        unit_base,
                        desc.near_receiver.to_bits(),
                    ],
                    push_size: std::mem::size_of::<Push>() as u32,
                    // The hemicube sees both sides: a back face occludes (the shader writes
                    // it 0).
                    cull_mode: vk::CullModeFlags::NONE,
                    depth,
                    sampled: (texture.image.view, texture.sampler),
                    storage: &[acos_buf.raw],
                    texel: &[poly_view.raw],
                },
            )
        };
        let pipeline = shaded("hemicube", DepthMode::Nearest)?;
        // The same vertex shader, culling and layout; no fragment shader, no colour writes.
        let prepass = if prepass {
            let depth = GraphicsPipeline::new(
                gpu,
                target.render_pass,
                &GraphicsPipelineDesc {
                    what: "hemicube depth pre-pass",
                    vert_spv: VERT_SPV,
                    frag_spv: None,
                    frag_constants: &[],
                    push_size: std::mem::size_of::<Push>() as u32,
                    cull_mode: vk::CullModeFlags::NONE,
                    depth: DepthMode::Nearest,
                    sampled: (texture.image.view, texture.sampler),
                    storage: &[acos_buf.raw],
                    texel: &[poly_view.raw],
                },
            )?;
            Some((
                depth,
                shaded("hemicube after the pre-pass", DepthMode::Equal)?,
            ))
        } else {
            None
        };
        Ok(VkHemicube {
            gpu: gpu.clone(),
            origin,
            // Anything nearer than this to the hemicube centre is clipped: 1e-7 of the scene
            // keeps a light 0.1 mm under a 5 m room's ceiling (2e-5 of it) in view.
            near: 1e-7 * diag,
            clip_offset: 1e-7 * diag,
            max_res,
            side,
            slots,
            in_flight: None,
            pipeline,
            prepass,
            prepass_from: PREPASS_FROM,
            target,
            mesh,
            unit_of,
            _poly_view: poly_view,
            _polys: poly_buf,
            _acos: acos_buf,
            _texture: texture,
        })
    }

    /// Whether this pass can draw a depth pre-pass (asked for, and not the floor shader).
    pub fn depth_prepass(&self) -> bool {
        self.prepass.is_some()
    }

    /// Shots at resolution `res` or more draw the pre-pass, where there is one (default
    /// [`PREPASS_FROM`]; 0: every shot, as the tests that compare its pixels ask).
    pub fn set_prepass_from(&mut self, res: u32) {
        self.prepass_from = res;
    }

    /// Whether a shot at `res` draws the pre-pass.
    fn prepass_at(&self, res: u32) -> bool {
        self.prepass.is_some() && res >= self.prepass_from
    }

    /// Records one submission of `tiles` (all at resolution `res`): per shot and face its
    /// index range (with a pre-pass followed by their reverse) or, when `indexed` is false,
    /// every vertex on every face; each shot into its tile's `3R x R` rectangle, copied to the
    /// staging buffer one after another.
    fn record(&self, slot: usize, tiles: &[Tile<'_>], res: u32, indexed: bool) -> Result<()> {
        let d = &self.gpu.device;
        let Slot {
            commands,
            indices,
            staging,
            timer,
            ..
        } = &self.slots[slot];
        let tile = vk::Extent2D {
            width: 3 * res,
            height: res,
        };
        let (right, bottom) = tiles.iter().fold((0, 0), |(r, b), t| {
            (r.max(t.origin.0 + 3 * res), b.max(t.origin.1 + res))
        });
        let area = vk::Extent2D {
            width: right,
            height: bottom,
        };
        let cmd = commands.begin()?;
        timer.reset(cmd);
        timer.begin(cmd, SCOPE_RASTER);
        self.target.begin_pass(cmd, area);
        unsafe {
            d.cmd_bind_vertex_buffers(cmd, 0, &[self.mesh.buffer.raw], &[0]);
            if indexed {
                d.cmd_bind_index_buffer(cmd, indices.raw, 0, vk::IndexType::UINT32);
            }
        }
        // The pre-pass draws each list forwards; the colour draw after it the reversed copy
        // that follows, so a depth tie goes to the triangle a single pass would keep.
        let draws = match &self.prepass {
            Some((depth, colour)) if self.prepass_at(res) => vec![(depth, false), (colour, true)],
            _ => vec![(&self.pipeline, false)],
        };
        for t in tiles {
            let pushes = self.pushes(t, indexed);
            for &(pipeline, reversed) in &draws {
                pipeline.bind(cmd);
                for (face, push) in &pushes {
                    let (x0, y0, w, h) = viewport(*face, res);
                    pipeline.set_viewport(
                        cmd,
                        vk::Rect2D {
                            offset: vk::Offset2D {
                                x: (t.origin.0 + x0) as i32,
                                y: (t.origin.1 + y0) as i32,
                            },
                            extent: vk::Extent2D {
                                width: w,
                                height: h,
                            },
                        },
                    );
                    pipeline.push(cmd, push);
                    let (first, count) = t.ranges[*face];
                    let first = if reversed { first + count } else { first };
                    unsafe {
                        if indexed {
                            d.cmd_draw_indexed(cmd, count, 1, first, 0, 0);
                        } else {
                            d.cmd_draw(cmd, self.mesh.vertex_count, 1, 0, 0);
                        }
                    }
                }
            }
        }
        self.target.end_pass(cmd);
        timer.end(cmd, SCOPE_RASTER);
        timer.begin(cmd, SCOPE_COPY);
        let origins: Vec<vk::Offset2D> = tiles
            .iter()
            .map(|t| vk::Offset2D {
                x: t.origin.0 as i32,
                y: t.origin.1 as i32,
            })
            .collect();
        self.target
            .record_readback_tiles(cmd, tile, &origins, staging);
        timer.end(cmd, SCOPE_COPY);
        commands.end()
    }

    /// The push constants of a tile's faces that are drawn (all five when not `indexed`).
    fn pushes(&self, t: &Tile<'_>, indexed: bool) -> Vec<(usize, Push)> {
        let shot = t.shot;
        // The shooter's corners as offsets from its centre, computed in f64: a shooter much
        // smaller than the scene keeps its full f32 precision (its corners relative to the
        // scene centre would lose it: 3e-5 absolute in a 1e3 scene against a 1e-3 light).
        // The centre goes in the w components; the shaders derive the normal from the offsets.
        let centre = relative(shot.centre, self.origin);
        let mut shooter = [[0.0f32; 4]; 4];
        for (k, c) in shot.corners.iter().enumerate() {
            let o = *c - shot.centre;
            shooter[k] = [o.x as f32, o.y as f32, o.z as f32, 0.0];
        }
        shooter[0][3] = self.clip_offset as f32;
        shooter[1][3] = centre[0];
        shooter[2][3] = centre[1];
        shooter[3][3] = centre[2];
        (0..5)
            .filter(|&face| !indexed || t.ranges[face].1 > 0)
            .map(|face| {
                let m: Mat4 = face_matrix(shot, face, self.origin, self.near).as_mat4();
                let push = Push {
                    view_proj: m.to_cols_array(),
                    shooter,
                };
                (face, push)
            })
            .collect()
    }

    /// Appends the index lists of one shot to `list`: per face (`lists[face]`, `None`: not
    /// drawn) its units' triangles, each list followed, when `reversed`, by the same triangles
    /// in reverse order (each triangle's corners in their own order, so its provoking vertex
    /// and clipping stay the same). Faces given the same slice share one list. Returns per face
    /// the first index and the count.
    fn append_indices(
        &self,
        list: &mut Vec<u32>,
        lists: [Option<&[u32]>; 5],
        reversed: bool,
    ) -> [(u32, u32); 5] {
        let mut ranges = [(0u32, 0u32); 5];
        for face in 0..5 {
            let Some(units) = lists[face] else {
                continue;
            };
            if let Some(same) =
                (0..face).find(|&f| lists[f].is_some_and(|l| std::ptr::eq(l, units)))
            {
                ranges[face] = ranges[same];
                continue;
            }
            let first = list.len();
            for &p in units {
                let (v, count) = self.mesh.poly_vertices[p as usize];
                list.extend(v..v + count);
            }
            let count = list.len() - first;
            if reversed {
                for k in (0..count / 3).rev() {
                    list.extend_from_within(first + 3 * k..first + 3 * k + 3);
                }
            }
            ranges[face] = (first as u32, count as u32);
        }
        ranges
    }

    /// Writes one shot's index lists ([`VkHemicube::append_indices`]) into the free slot and
    /// keeps their ranges there.
    fn write_indices(&mut self, lists: [Option<&[u32]>; 5], reversed: bool) -> Result<()> {
        let mut list: Vec<u32> = Vec::with_capacity(self.mesh.vertex_count as usize);
        let ranges = self.append_indices(&mut list, lists, reversed);
        let slot = self.free_slot();
        self.slots[slot].ranges = ranges;
        self.upload_indices(slot, &list)
    }

    /// Writes `list` to `slot`'s index buffer, which grows when it must (the slot is not in
    /// flight).
    fn upload_indices(&mut self, slot: usize, list: &[u32]) -> Result<()> {
        let bytes = 4 * list.len() as u64;
        let indices = &mut self.slots[slot].indices;
        if bytes > indices.size {
            *indices = Buffer::new(
                &self.gpu,
                "hemicube indices",
                bytes.next_power_of_two(),
                vk::BufferUsageFlags::INDEX_BUFFER,
                gpu_allocator::MemoryLocation::CpuToGpu,
            )?;
        }
        indices.write(list)
    }

    /// The slot the next submission records into: the one not in flight.
    fn free_slot(&self) -> usize {
        match self.in_flight {
            Some((s, _, _)) => 1 - s,
            None => 0,
        }
    }

    /// The units that draw a culling's kept polygons, per face, near first
    /// ([`units_near_first`]).
    fn culled_units(&self, culling: &Culling) -> [Vec<u32>; 5] {
        culling
            .face_polygons
            .each_ref()
            .map(|l| units_near_first(l, &self.unit_of, &culling.distance_sq))
    }

    /// Checks a shot's resolution against this pass.
    fn check_res(&self, res: u32) -> Result<()> {
        if res < 2 || !res.is_multiple_of(2) || res > self.max_res {
            return Err(Error::setting(
                Setting::MaxRes,
                format!(
                    "shot resolution {res} must be even, in [2, {}]",
                    self.max_res
                ),
            ));
        }
        Ok(())
    }
}

/// The draw units of `polygons` (in polygon order, so a unit's pieces are adjacent), each
/// once, ordered by the nearest of its pieces' `distance_sq` (ties in unit order). A unit is
/// drawn whole when any of its pieces is kept: the others lie wholly behind the shooter's plane
/// or outside the face, where clipping removes them anyway. Near units first let the depth test
/// reject the fragments behind them before the analytic shader runs: on lavapipe the one-pass
/// raster of the room and the hall to unshot 1 % took 12 % and 10 % less than in polygon order
/// (docs/results.md, "Near polygons drawn first, measured"). Which fragment wins is decided by
/// depth, so the pixels change only where fragments tie at the nearest depth (coplanar
/// polygons), where the first drawn is kept, in this order by every draw of the shot.
fn units_near_first(polygons: &[u32], unit_of: &[u32], distance_sq: &[f32]) -> Vec<u32> {
    let mut keyed: Vec<(f32, u32)> = Vec::with_capacity(polygons.len());
    for &p in polygons {
        let (u, d) = (unit_of[p as usize], distance_sq[p as usize]);
        match keyed.last_mut() {
            Some(last) if last.1 == u => last.0 = last.0.min(d),
            _ => keyed.push((d, u)),
        }
    }
    keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    keyed.into_iter().map(|(_, u)| u).collect()
}

impl Hemicube for VkHemicube {
    fn render(&mut self, shot: &Shot) -> Result<Readback<'_>> {
        // One pass draws every vertex; a pre-pass needs the list for its reversed copy.
        let indexed = self.prepass_at(shot.res);
        if indexed {
            let all: Vec<u32> = (0..self.mesh.poly_vertices.len() as u32).collect();
            self.write_indices([Some(&all[..]); 5], true)?;
        }
        self.render_impl(shot, indexed)
    }

    fn render_culled(&mut self, shot: &Shot, culling: &Culling) -> Result<Readback<'_>> {
        let units = self.culled_units(culling);
        let lists = units.each_ref().map(|l| (!l.is_empty()).then_some(&l[..]));
        self.write_indices(lists, self.prepass_at(shot.res))?;
        self.render_impl(shot, true)
    }

    fn max_res(&self) -> u32 {
        self.max_res
    }

    /// As many `3R x R` tiles as the `3 side x side` attachment holds: `(side / R)^2`.
    fn batch_capacity(&self, res: u32) -> usize {
        let per_row = (self.side / res.max(1)) as usize;
        (per_row * per_row).max(1)
    }

    /// Every shot into its own tile of the one attachment, in one render pass, one copy and
    /// one submission ([`Hemicube::submit_batch`]), waited on at once.
    fn render_batch(
        &mut self,
        shots: &[(Shot, Option<Culling>)],
        out: &mut Vec<[f32; 4]>,
    ) -> Result<RenderTiming> {
        if shots.is_empty() {
            return Ok(RenderTiming::default());
        }
        self.submit_batch(shots)?;
        self.collect_batch(out)
    }

    fn draws_ahead(&self) -> bool {
        true
    }

    /// Row-major tiles `3R x R`, `side / R` to a row, recorded into the slot not in flight and
    /// submitted without waiting. Each tile's draws are a single shot's (the same lists, pushes
    /// and viewports moved by the tile's origin, which the shaders never read).
    fn submit_batch(&mut self, shots: &[(Shot, Option<Culling>)]) -> Result<()> {
        let Some((first, _)) = shots.first() else {
            return Err(Error::Mismatch("a batch of no hemicubes".into()));
        };
        if self.in_flight.is_some() {
            return Err(Error::Mismatch(
                "a batch submitted while another is in flight".into(),
            ));
        }
        let res = first.res;
        self.check_res(res)?;
        if let Some((s, _)) = shots.iter().find(|(s, _)| s.res != res) {
            return Err(Error::Mismatch(format!(
                "a batch of hemicubes at R = {res} holds one at R = {}",
                s.res
            )));
        }
        let capacity = self.batch_capacity(res);
        if shots.len() > capacity {
            return Err(Error::Mismatch(format!(
                "a batch of {} hemicubes at R = {res}; the attachment holds {capacity}",
                shots.len()
            )));
        }
        let reversed = self.prepass_at(res);
        let all: Vec<u32> = (0..self.mesh.poly_vertices.len() as u32).collect();
        let per_row = self.side / res;
        let mut list: Vec<u32> = Vec::new();
        let mut ranges = Vec::with_capacity(shots.len());
        for (shot, culling) in shots {
            let r = match culling {
                Some(c) => {
                    let units = self.culled_units(c);
                    let lists = units.each_ref().map(|l| (!l.is_empty()).then_some(&l[..]));
                    self.append_indices(&mut list, lists, reversed)
                }
                None => self.append_indices(&mut list, [Some(&all[..]); 5], reversed),
            };
            ranges.push((shot, r));
        }
        let slot = self.free_slot();
        self.upload_indices(slot, &list)?;
        let tiles: Vec<Tile<'_>> = ranges
            .into_iter()
            .enumerate()
            .map(|(i, (shot, ranges))| {
                let i = i as u32;
                Tile {
                    shot,
                    origin: ((i % per_row) * 3 * res, (i / per_row) * res),
                    ranges,
                }
            })
            .collect();
        self.record(slot, &tiles, res, true)?;
        self.slots[slot].commands.submit()?;
        self.in_flight = Some((slot, shots.len(), res));
        Ok(())
    }

    fn collect_batch(&mut self, out: &mut Vec<[f32; 4]>) -> Result<RenderTiming> {
        let Some((slot, count, res)) = self.in_flight else {
            return Err(Error::Mismatch("no batch in flight to collect".into()));
        };
        let t0 = Instant::now();
        let s = &self.slots[slot];
        let waited = s.commands.wait();
        // Whatever the wait said, the submission is over (or the device is lost): the slot is
        // free again.
        self.in_flight = None;
        waited?;
        let scopes = s.timer.read()?;
        let pixels = read_rgba32f(&s.staging, count * pixel_count(res))?;
        out.extend_from_slice(pixels);
        Ok(RenderTiming {
            raster_s: scopes[SCOPE_RASTER as usize],
            readback_s: scopes[SCOPE_COPY as usize],
            wait_s: t0.elapsed().as_secs_f64(),
        })
    }
}

impl VkHemicube {
    /// One shot alone, in the slot not in flight (its index lists written there), waited on.
    fn render_impl(&mut self, shot: &Shot, indexed: bool) -> Result<Readback<'_>> {
        self.check_res(shot.res)?;
        let slot = self.free_slot();
        let tile = Tile {
            shot,
            origin: (0, 0),
            ranges: self.slots[slot].ranges,
        };
        self.record(slot, &[tile], shot.res, indexed)?;
        let t0 = Instant::now();
        let s = &self.slots[slot];
        s.commands.submit_and_wait()?;
        let scopes = s.timer.read()?;
        let pixels = read_rgba32f(&s.staging, pixel_count(shot.res))?;
        let wait_s = t0.elapsed().as_secs_f64();
        Ok(Readback {
            res: shot.res,
            pixels,
            timing: RenderTiming {
                raster_s: scopes[SCOPE_RASTER as usize],
                readback_s: scopes[SCOPE_COPY as usize],
                wait_s,
            },
        })
    }
}

impl Drop for VkHemicube {
    fn drop(&mut self) {
        // Nothing is in flight: every submission was waited on. Wait anyway in case a wait
        // failed part-way; the fields are destroyed after this.
        let _ = unsafe { self.gpu.device.device_wait_idle() };
    }
}

#[cfg(test)]
mod tests {
    use super::units_near_first;

    #[test]
    fn units_are_drawn_once_each_nearest_piece_first() {
        // Polygons 0-1 are unit 0's pieces, 2 is unit 1, 3-5 unit 2, 6 unit 3 (unit 3's
        // distance ties unit 1's).
        let unit_of = [0, 0, 1, 2, 2, 2, 3];
        let distance_sq = [9.0, 4.0, 5.0, 8.0, 1.0, 7.0, 5.0];
        assert_eq!(
            units_near_first(&[0, 1, 2, 3, 4, 5, 6], &unit_of, &distance_sq),
            vec![2, 0, 1, 3]
        );
        // A unit whose nearer piece was culled is placed by the pieces kept.
        assert_eq!(
            units_near_first(&[0, 2, 5], &unit_of, &distance_sq),
            vec![1, 2, 0]
        );
        assert!(units_near_first(&[], &unit_of, &distance_sq).is_empty());
    }
}
