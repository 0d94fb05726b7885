//! The graphics pipeline both passes draw the scene's [`Vertex`] stream with, and what it binds.
//!
//! Fixed: triangle lists; reversed-Z depth; one colour attachment written without blending;
//! viewport and scissor dynamic (one pass draws several faces); one descriptor set whose
//! binding 0 is a combined image sampler and bindings 1.. storage buffers, all read by the
//! fragment stage; one push-constant block shared by the vertex and fragment stages. Chosen per
//! pass by [`GraphicsPipelineDesc`]: the shaders (no fragment shader: a depth-only pre-pass that
//! writes no colour), the fragment shader's specialisation constants, the push-constant size,
//! the cull mode, the depth test ([`DepthMode`]) and what is bound.

use super::mesh::Vertex;
use super::{vk_err, Gpu};
use crate::error::{Error, Result};
use ash::vk;

/// Creation parameters of a [`GraphicsPipeline`].
pub(crate) struct GraphicsPipelineDesc<'a> {
    /// Names the pass in errors.
    pub what: &'static str,
    pub vert_spv: &'a [u8],
    /// `None`: no fragment stage and the colour attachment's writes masked off, a depth-only
    /// pass.
    pub frag_spv: Option<&'a [u8]>,
    /// The fragment shader's specialisation constants: `constant_id = i` is `frag_constants[i]`.
    pub frag_constants: &'a [u32],
    /// Bytes of the push-constant block.
    pub push_size: u32,
    pub cull_mode: vk::CullModeFlags,
    pub depth: DepthMode,
    /// Binding 0: the image view and sampler, in `SHADER_READ_ONLY_OPTIMAL` when drawn.
    pub sampled: (vk::ImageView, vk::Sampler),
    /// Bindings 1, 2, ...: whole buffers.
    pub storage: &'a [vk::Buffer],
    /// The bindings after those: uniform texel buffers.
    pub texel: &'a [vk::BufferView],
}

/// The depth test and write of a [`GraphicsPipeline`] (reversed-Z: greater is nearer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum DepthMode {
    /// Test `GREATER` and write: the nearest fragment so far wins, a tie keeps the earlier one.
    Nearest,
    /// Test `EQUAL`, no writes: only fragments at the depth an earlier pass left pass, every
    /// one of them (a tie is won by the last drawn).
    Equal,
}

/// Owns the pipeline, its layout and its one descriptor set (with the set's layout and pool).
/// `Drop` destroys them in reverse order of creation; the owner keeps it until nothing that
/// uses it is in flight.
pub(crate) struct GraphicsPipeline {
    pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    pool: vk::DescriptorPool,
    set: vk::DescriptorSet,
    gpu: Gpu,
}

impl GraphicsPipeline {
    /// A pipeline for subpass 0 of `render_pass`.
    pub(crate) fn new(
        gpu: &Gpu,
        render_pass: vk::RenderPass,
        desc: &GraphicsPipelineDesc,
    ) -> Result<GraphicsPipeline> {
        // Null handles are skipped by Drop, so a failure below releases what exists.
        let mut this = GraphicsPipeline {
            pipeline: vk::Pipeline::null(),
            layout: vk::PipelineLayout::null(),
            set_layout: vk::DescriptorSetLayout::null(),
            pool: vk::DescriptorPool::null(),
            set: vk::DescriptorSet::null(),
            gpu: gpu.clone(),
        };
        this.create_descriptors(desc)?;
        this.create_pipeline(render_pass, desc)?;
        Ok(this)
    }

    fn create_descriptors(&mut self, desc: &GraphicsPipelineDesc) -> Result<()> {
        let d = &self.gpu.device;
        let binding = |b: usize, ty| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(b as u32)
                .descriptor_type(ty)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::FRAGMENT)
        };
        let bindings: Vec<_> =
            std::iter::once(binding(0, vk::DescriptorType::COMBINED_IMAGE_SAMPLER))
                .chain(
                    (1..=desc.storage.len())
                        .map(|b| binding(b, vk::DescriptorType::STORAGE_BUFFER)),
                )
                .chain((0..desc.texel.len()).map(|t| {
                    binding(
                        1 + desc.storage.len() + t,
                        vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
                    )
                }))
                .collect();
        let info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings);
        self.set_layout = unsafe { d.create_descriptor_set_layout(&info, None) }
            .map_err(vk_err("vkCreateDescriptorSetLayout"))?;
        let mut sizes = vec![vk::DescriptorPoolSize {
            ty: vk::DescriptorType::COMBINED_IMAGE_SAMPLER,
            descriptor_count: 1,
        }];
        if !desc.storage.is_empty() {
            sizes.push(vk::DescriptorPoolSize {
                ty: vk::DescriptorType::STORAGE_BUFFER,
                descriptor_count: desc.storage.len() as u32,
            });
        }
        if !desc.texel.is_empty() {
            sizes.push(vk::DescriptorPoolSize {
                ty: vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
                descriptor_count: desc.texel.len() as u32,
            });
        }
        let pool_info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(1)
            .pool_sizes(&sizes);
        self.pool = unsafe { d.create_descriptor_pool(&pool_info, None) }
            .map_err(vk_err("vkCreateDescriptorPool"))?;
        let layouts = [self.set_layout];
        let alloc = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.pool)
            .set_layouts(&layouts);
        self.set = unsafe { d.allocate_descriptor_sets(&alloc) }
            .map_err(vk_err("vkAllocateDescriptorSets"))?[0];
        let image_info = [vk::DescriptorImageInfo {
            sampler: desc.sampled.1,
            image_view: desc.sampled.0,
            image_layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        }];
        let buffer_infos: Vec<[vk::DescriptorBufferInfo; 1]> = desc
            .storage
            .iter()
            .map(|&buffer| {
                [vk::DescriptorBufferInfo {
                    buffer,
                    offset: 0,
                    range: vk::WHOLE_SIZE,
                }]
            })
            .collect();
        let writes: Vec<_> = std::iter::once(
            vk::WriteDescriptorSet::default()
                .dst_set(self.set)
                .dst_binding(0)
                .descriptor_type(vk::DescriptorType::COMBINED_IMAGE_SAMPLER)
                .image_info(&image_info),
        )
        .chain(buffer_infos.iter().enumerate().map(|(i, info)| {
            vk::WriteDescriptorSet::default()
                .dst_set(self.set)
                .dst_binding(i as u32 + 1)
                .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                .buffer_info(info)
        }))
        .chain(desc.texel.iter().enumerate().map(|(t, view)| {
            vk::WriteDescriptorSet::default()
                .dst_set(self.set)
                .dst_binding((1 + desc.storage.len() + t) as u32)
                .descriptor_type(vk::DescriptorType::UNIFORM_TEXEL_BUFFER)
                .texel_buffer_view(std::slice::from_ref(view))
        }))
        .collect();
        unsafe { d.update_descriptor_sets(&writes, &[]) };
        Ok(())
    }

    fn create_pipeline(
        &mut self,
        render_pass: vk::RenderPass,
        desc: &GraphicsPipelineDesc,
    ) -> Result<()> {
        let d = &self.gpu.device;
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
            offset: 0,
            size: desc.push_size,
        }];
        let max_push = self.gpu.limits().max_push_constants_size;
        if desc.push_size > max_push {
            return Err(Error::DeviceLimit(format!(
                "the {} needs {} bytes of push constants; the device has {max_push}",
                desc.what, desc.push_size
            )));
        }
        let layouts = [self.set_layout];
        let info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(&layouts)
            .push_constant_ranges(&ranges);
        self.layout = unsafe { d.create_pipeline_layout(&info, None) }
            .map_err(vk_err("vkCreatePipelineLayout"))?;
        let vert = shader_module(&self.gpu, desc.vert_spv)?;
        let frag = match desc.frag_spv.map(|spv| shader_module(&self.gpu, spv)) {
            None => vk::ShaderModule::null(),
            Some(Ok(f)) => f,
            Some(Err(e)) => {
                unsafe { d.destroy_shader_module(vert, None) };
                return Err(e);
            }
        };
        let spec_entries: Vec<_> = (0..desc.frag_constants.len() as u32)
            .map(|i| vk::SpecializationMapEntry {
                constant_id: i,
                offset: 4 * i,
                size: 4,
            })
            .collect();
        let spec_data: Vec<u8> = desc
            .frag_constants
            .iter()
            .flat_map(|c| c.to_ne_bytes())
            .collect();
        let spec = vk::SpecializationInfo::default()
            .map_entries(&spec_entries)
            .data(&spec_data);
        let mut frag_stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::FRAGMENT)
            .module(frag)
            .name(c"main");
        if !desc.frag_constants.is_empty() {
            frag_stage = frag_stage.specialization_info(&spec);
        }
        let stages = [
            vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::VERTEX)
                .module(vert)
                .name(c"main"),
            frag_stage,
        ];
        let stages = if desc.frag_spv.is_some() {
            &stages[..]
        } else {
            &stages[..1]
        };
        let vertex_input = vk::PipelineVertexInputStateCreateInfo::default()
            .vertex_binding_descriptions(&Vertex::BINDINGS)
            .vertex_attribute_descriptions(&Vertex::ATTRIBUTES);
        let assembly = vk::PipelineInputAssemblyStateCreateInfo::default()
            .topology(vk::PrimitiveTopology::TRIANGLE_LIST);
        let viewport = vk::PipelineViewportStateCreateInfo::default()
            .viewport_count(1)
            .scissor_count(1);
        let raster = vk::PipelineRasterizationStateCreateInfo::default()
            .polygon_mode(vk::PolygonMode::FILL)
            .cull_mode(desc.cull_mode)
            .front_face(vk::FrontFace::COUNTER_CLOCKWISE)
            .line_width(1.0);
        let multisample = vk::PipelineMultisampleStateCreateInfo::default()
            .rasterization_samples(vk::SampleCountFlags::TYPE_1);
        let (compare, write) = match desc.depth {
            DepthMode::Nearest => (vk::CompareOp::GREATER, true),
            DepthMode::Equal => (vk::CompareOp::EQUAL, false),
        };
        let depth = vk::PipelineDepthStencilStateCreateInfo::default()
            .depth_test_enable(true)
            .depth_write_enable(write)
            .depth_compare_op(compare);
        let blend_attachments = [vk::PipelineColorBlendAttachmentState::default()
            .color_write_mask(if desc.frag_spv.is_some() {
                vk::ColorComponentFlags::RGBA
            } else {
                vk::ColorComponentFlags::empty()
            })];
        let blend =
            vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend_attachments);
        let dynamic_states = [vk::DynamicState::VIEWPORT, vk::DynamicState::SCISSOR];
        let dynamic = vk::PipelineDynamicStateCreateInfo::default().dynamic_states(&dynamic_states);
        let info = [vk::GraphicsPipelineCreateInfo::default()
            .stages(stages)
            .vertex_input_state(&vertex_input)
            .input_assembly_state(&assembly)
            .viewport_state(&viewport)
            .rasterization_state(&raster)
            .multisample_state(&multisample)
            .depth_stencil_state(&depth)
            .color_blend_state(&blend)
            .dynamic_state(&dynamic)
            .layout(self.layout)
            .render_pass(render_pass)
            .subpass(0)];
        let result = unsafe { d.create_graphics_pipelines(vk::PipelineCache::null(), &info, None) };
        unsafe {
            d.destroy_shader_module(vert, None);
            if frag != vk::ShaderModule::null() {
                d.destroy_shader_module(frag, None);
            }
        }
        self.pipeline = result.map_err(|(_, r)| vk_err("vkCreateGraphicsPipelines")(r))?[0];
        Ok(())
    }

    /// Records binding the pipeline and its descriptor set. `cmd` must be recording.
    pub(crate) fn bind(&self, cmd: vk::CommandBuffer) {
        let d = &self.gpu.device;
        unsafe {
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, self.pipeline);
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::GRAPHICS,
                self.layout,
                0,
                &[self.set],
                &[],
            );
        }
    }

    /// Records the viewport (depth range 0 to 1) and the scissor, both `rect`.
    pub(crate) fn set_viewport(&self, cmd: vk::CommandBuffer, rect: vk::Rect2D) {
        let vp = [vk::Viewport {
            x: rect.offset.x as f32,
            y: rect.offset.y as f32,
            width: rect.extent.width as f32,
            height: rect.extent.height as f32,
            min_depth: 0.0,
            max_depth: 1.0,
        }];
        let d = &self.gpu.device;
        unsafe {
            d.cmd_set_viewport(cmd, 0, &vp);
            d.cmd_set_scissor(cmd, 0, &[rect]);
        }
    }

    /// Records the push of `push` (plain `repr(C)` data of the desc's `push_size`) to both
    /// stages.
    pub(crate) fn push<T: Copy>(&self, cmd: vk::CommandBuffer, push: &T) {
        // SAFETY: T is Copy plain data; the slice covers exactly its bytes.
        let bytes = unsafe {
            std::slice::from_raw_parts(push as *const T as *const u8, std::mem::size_of::<T>())
        };
        unsafe {
            self.gpu.device.cmd_push_constants(
                cmd,
                self.layout,
                vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                0,
                bytes,
            )
        };
    }
}

impl Drop for GraphicsPipeline {
    fn drop(&mut self) {
        let d = &self.gpu.device;
        unsafe {
            if self.pipeline != vk::Pipeline::null() {
                d.destroy_pipeline(self.pipeline, None);
            }
            if self.layout != vk::PipelineLayout::null() {
                d.destroy_pipeline_layout(self.layout, None);
            }
            if self.pool != vk::DescriptorPool::null() {
                d.destroy_descriptor_pool(self.pool, None);
            }
            if self.set_layout != vk::DescriptorSetLayout::null() {
                d.destroy_descriptor_set_layout(self.set_layout, None);
            }
        }
    }
}

/// A shader module from embedded SPIR-V.
fn shader_module(gpu: &Gpu, spv: &[u8]) -> Result<vk::ShaderModule> {
    let words: Vec<u32> = spv
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let info = vk::ShaderModuleCreateInfo::default().code(&words);
    unsafe { gpu.device.create_shader_module(&info, None) }.map_err(vk_err("vkCreateShaderModule"))
}
