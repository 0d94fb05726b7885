//! The render target both passes draw into and read back: a colour attachment and a D32 depth
//! attachment of one extent, the render pass over them (one subpass), and its framebuffer.
//!
//! Each pass clears colour to 0 and depth to 0 (reversed-Z: 0 is the far plane), keeps the colour
//! and ends with it in `TRANSFER_SRC_OPTIMAL`, discards the depth. Synchronisation lives in the
//! render pass's two external dependencies: the previous submission's copy out of the colour
//! image (and its depth writes) come before this pass's clears, and this pass's colour writes
//! come before the copy [`ColorDepthTarget::record_readback`] records after it.

use super::memory::{Image, Staging};
use super::transfer::color_region;
use super::{vk_err, Gpu};
use crate::error::{Error, Result};
use ash::vk;

const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;

/// Creation parameters of a [`ColorDepthTarget`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct TargetDesc {
    /// Names of the colour and depth images, for memory errors.
    pub color_what: &'static str,
    pub depth_what: &'static str,
    pub color_format: vk::Format,
    pub extent: vk::Extent2D,
}

/// Owns the images, the render pass and the framebuffer. `Drop` destroys the framebuffer, then
/// the render pass, then the images (their fields); the owner keeps it until nothing that uses
/// it is in flight.
pub(crate) struct ColorDepthTarget {
    pub render_pass: vk::RenderPass,
    framebuffer: vk::Framebuffer,
    /// `COLOR_ATTACHMENT | TRANSFER_SRC`.
    pub color: Image,
    _depth: Image,
    gpu: Gpu,
}

impl ColorDepthTarget {
    pub(crate) fn new(gpu: &Gpu, desc: &TargetDesc) -> Result<ColorDepthTarget> {
        let color = Image::new(
            gpu,
            desc.color_what,
            desc.color_format,
            desc.extent,
            1,
            vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::TRANSFER_SRC,
            vk::ImageAspectFlags::COLOR,
        )?;
        let depth = Image::new(
            gpu,
            desc.depth_what,
            DEPTH_FORMAT,
            desc.extent,
            1,
            vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT,
            vk::ImageAspectFlags::DEPTH,
        )?;
        // Null handles are skipped by Drop, so a failure below releases what exists.
        let mut this = ColorDepthTarget {
            render_pass: vk::RenderPass::null(),
            framebuffer: vk::Framebuffer::null(),
            color,
            _depth: depth,
            gpu: gpu.clone(),
        };
        let d = &gpu.device;
        let attachments = [
            vk::AttachmentDescription::default()
                .format(desc.color_format)
                .samples(vk::SampleCountFlags::TYPE_1)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::STORE)
                .stencil_load_op(vk::AttachmentLoadOp::DONT_CARE)
                .stencil_store_op(vk::AttachmentStoreOp::DONT_CARE)
                .initial_layout(vk::ImageLayout::UNDEFINED)
                .final_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL),
            vk::AttachmentDescription::default()
                .format(DEPTH_FORMAT)
                .samples(vk::SampleCountFlags::TYPE_1)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::DONT_CARE)
                .stencil_load_op(vk::AttachmentLoadOp::DONT_CARE)
                .stencil_store_op(vk::AttachmentStoreOp::DONT_CARE)
                .initial_layout(vk::ImageLayout::UNDEFINED)
                .final_layout(vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL),
        ];
        let color_ref = [vk::AttachmentReference {
            attachment: 0,
            layout: vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
        }];
        let depth_ref = vk::AttachmentReference {
            attachment: 1,
            layout: vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
        };
        let subpass = [vk::SubpassDescription::default()
            .pipeline_bind_point(vk::PipelineBindPoint::GRAPHICS)
            .color_attachments(&color_ref)
            .depth_stencil_attachment(&depth_ref)];
        let fragment_tests = vk::PipelineStageFlags::EARLY_FRAGMENT_TESTS
            | vk::PipelineStageFlags::LATE_FRAGMENT_TESTS;
        let deps = [
            // The previous submission's copy has read the colour image before this pass
            // clears it.
            vk::SubpassDependency::default()
                .src_subpass(vk::SUBPASS_EXTERNAL)
                .dst_subpass(0)
                .src_stage_mask(vk::PipelineStageFlags::TRANSFER | fragment_tests)
                .dst_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT | fragment_tests)
                .src_access_mask(
                    vk::AccessFlags::TRANSFER_READ
                        | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE,
                )
                .dst_access_mask(
                    vk::AccessFlags::COLOR_ATTACHMENT_WRITE
                        | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE,
                ),
            // The colour writes are done before the copy reads them.
            vk::SubpassDependency::default()
                .src_subpass(0)
                .dst_subpass(vk::SUBPASS_EXTERNAL)
                .src_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT)
                .dst_stage_mask(vk::PipelineStageFlags::TRANSFER)
                .src_access_mask(vk::AccessFlags::COLOR_ATTACHMENT_WRITE)
                .dst_access_mask(vk::AccessFlags::TRANSFER_READ),
        ];
        let info = vk::RenderPassCreateInfo::default()
            .attachments(&attachments)
            .subpasses(&subpass)
            .dependencies(&deps);
        this.render_pass =
            unsafe { d.create_render_pass(&info, None) }.map_err(vk_err("vkCreateRenderPass"))?;
        let views = [this.color.view, this._depth.view];
        let fb = vk::FramebufferCreateInfo::default()
            .render_pass(this.render_pass)
            .attachments(&views)
            .width(desc.extent.width)
            .height(desc.extent.height)
            .layers(1);
        this.framebuffer =
            unsafe { d.create_framebuffer(&fb, None) }.map_err(vk_err("vkCreateFramebuffer"))?;
        Ok(this)
    }

    /// Records the start of the pass over the top-left `area`, clearing colour and depth to 0.
    /// `cmd` must be recording.
    pub(crate) fn begin_pass(&self, cmd: vk::CommandBuffer, area: vk::Extent2D) {
        let clear = [
            vk::ClearValue {
                color: vk::ClearColorValue { float32: [0.0; 4] },
            },
            vk::ClearValue {
                depth_stencil: vk::ClearDepthStencilValue {
                    depth: 0.0,
                    stencil: 0,
                },
            },
        ];
        let rp = vk::RenderPassBeginInfo::default()
            .render_pass(self.render_pass)
            .framebuffer(self.framebuffer)
            .render_area(vk::Rect2D {
                offset: vk::Offset2D::default(),
                extent: area,
            })
            .clear_values(&clear);
        unsafe {
            self.gpu
                .device
                .cmd_begin_render_pass(cmd, &rp, vk::SubpassContents::INLINE)
        };
    }

    /// Records the end of the pass.
    pub(crate) fn end_pass(&self, cmd: vk::CommandBuffer) {
        unsafe { self.gpu.device.cmd_end_render_pass(cmd) };
    }

    /// Records, after the pass, the copy of the colour image's top-left `area` into `staging`
    /// (rows tightly packed, row 0 first) and the barrier that makes it visible to host reads
    /// once the submission's fence has signalled.
    pub(crate) fn record_readback(
        &self,
        cmd: vk::CommandBuffer,
        area: vk::Extent2D,
        staging: &Staging,
    ) {
        self.record_readback_tiles(cmd, area, &[vk::Offset2D::default()], staging);
    }

    /// As [`ColorDepthTarget::record_readback`], for several `extent` rectangles at `origins`:
    /// each lands tightly packed after the one before it in `staging` (16-byte texels: the
    /// offsets assume an RGBA32F colour image, as the hemicube's).
    pub(crate) fn record_readback_tiles(
        &self,
        cmd: vk::CommandBuffer,
        extent: vk::Extent2D,
        origins: &[vk::Offset2D],
        staging: &Staging,
    ) {
        let d = &self.gpu.device;
        let bytes = 16 * u64::from(extent.width) * u64::from(extent.height);
        let region: Vec<vk::BufferImageCopy> = origins
            .iter()
            .enumerate()
            .map(|(i, o)| {
                color_region(0, extent)
                    .buffer_offset(i as u64 * bytes)
                    .buffer_row_length(extent.width)
                    .buffer_image_height(extent.height)
                    .image_offset(vk::Offset3D {
                        x: o.x,
                        y: o.y,
                        z: 0,
                    })
            })
            .collect();
        let to_host = [vk::BufferMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .buffer(staging.raw)
            .offset(0)
            .size(vk::WHOLE_SIZE)];
        unsafe {
            d.cmd_copy_image_to_buffer(
                cmd,
                self.color.raw,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                staging.raw,
                &region,
            );
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &[],
                &to_host,
                &[],
            );
        }
    }
}

impl Drop for ColorDepthTarget {
    fn drop(&mut self) {
        let d = &self.gpu.device;
        unsafe {
            if self.framebuffer != vk::Framebuffer::null() {
                d.destroy_framebuffer(self.framebuffer, None);
            }
            if self.render_pass != vk::RenderPass::null() {
                d.destroy_render_pass(self.render_pass, None);
            }
        }
    }
}

/// The first `count` RGBA32F pixels of a readback, after its submission's fence.
pub(crate) fn read_rgba32f(staging: &Staging, count: usize) -> Result<&[[f32; 4]]> {
    as_rgba32f(staging.read((count * 16) as u64)?, count)
}

/// The first `count` RGBA32F pixels of `bytes`, or an error when `bytes` holds fewer (a
/// staging buffer smaller than the image asked of it) or is not aligned for `f32`.
fn as_rgba32f(bytes: &[u8], count: usize) -> Result<&[[f32; 4]]> {
    // SAFETY: every bit pattern is a valid f32; `align_to` only yields whole, aligned elements.
    let (head, pixels, _) = unsafe { bytes.align_to::<[f32; 4]>() };
    if !head.is_empty() || pixels.len() < count {
        return Err(Error::Mismatch(format!(
            "a readback of {count} RGBA32F pixels from {} mapped bytes{}",
            bytes.len(),
            if head.is_empty() { "" } else { " (misaligned)" }
        )));
    }
    Ok(&pixels[..count])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_or_misaligned_mapping_is_an_error_not_a_longer_slice() {
        let words = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        // SAFETY: viewing f32s as bytes.
        let bytes: &[u8] = unsafe { std::slice::from_raw_parts(words.as_ptr().cast(), 32) };
        assert_eq!(
            as_rgba32f(bytes, 2).unwrap(),
            &[[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]
        );
        assert_eq!(as_rgba32f(bytes, 1).unwrap().len(), 1);
        assert!(matches!(as_rgba32f(bytes, 3), Err(Error::Mismatch(_))));
        assert!(matches!(
            as_rgba32f(&bytes[1..], 1),
            Err(Error::Mismatch(_))
        ));
    }
}
