//! The ONE shared mipmapped ID texture. Level `m` of a `2^N x 2^N` `R32_UINT` texture holds at
//! texel `(x, y)` the node `(N - m, x, y)`, packed as `level << 26 | y << 13 | x`; the polygon
//! comes from the draw, so every polygon samples the same texture and the hardware's implicit
//! mip choice picks, per pixel, the node level whose texels are about one pixel in size.

use super::memory::{Buffer, Image};
use super::sampler::NearestSampler;
use super::transfer::{color_region, upload_image_levels, ImageUse};
use super::Gpu;
use crate::error::{Error, Result, Setting};
use ash::vk;

/// Packs a node the way the texture stores it (the fragment shader unpacks it).
pub fn pack(level: u32, x: u32, y: u32) -> u32 {
    (level << 26) | (y << 13) | x
}

/// The texture, its sampler and its level count.
pub struct IdTexture {
    pub image: Image,
    pub sampler: vk::Sampler,
    /// `N`: the finest node level the texture holds (texture size `2^N`).
    pub levels: u8,
    /// Owns `sampler`.
    _sampler: NearestSampler,
}

impl IdTexture {
    /// A texture for node levels `0..=levels`, sampled with `lod_bias`.
    pub fn new(gpu: &Gpu, levels: u8, lod_bias: f32) -> Result<IdTexture> {
        if levels > 12 {
            return Err(Error::IdLimit(format!(
                "ID texture level {levels} exceeds 12"
            )));
        }
        let size = 1u32 << levels;
        if size > gpu.limits().max_image_dimension2_d {
            return Err(Error::DeviceLimit(format!(
                "ID texture {size}x{size} exceeds the device's maxImageDimension2D {}; lower the deepest level",
                gpu.limits().max_image_dimension2_d
            )));
        }
        let max_bias = gpu.limits().max_sampler_lod_bias;
        if !lod_bias.is_finite() || lod_bias.abs() > max_bias {
            return Err(Error::setting(
                Setting::LodBias,
                format!("{lod_bias} is outside the device's +-{max_bias}"),
            ));
        }
        let mips = u32::from(levels) + 1;
        let image = Image::new(
            gpu,
            "ID texture",
            vk::Format::R32_UINT,
            vk::Extent2D {
                width: size,
                height: size,
            },
            mips,
            vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            vk::ImageAspectFlags::COLOR,
        )?;
        // All levels in one upload buffer, level after level.
        let mut texels = Vec::new();
        let count = ((size as usize * size as usize) * 4) / 3 + 1;
        texels.try_reserve_exact(count).map_err(|e| Error::Memory {
            what: "ID texture upload",
            msg: format!("{count} texels: {e}"),
        })?;
        let mut regions = Vec::with_capacity(mips as usize);
        for m in 0..mips {
            let level = u32::from(levels) - m;
            let n = 1u32 << level;
            regions.push(
                color_region(
                    m,
                    vk::Extent2D {
                        width: n,
                        height: n,
                    },
                )
                .buffer_offset((texels.len() * 4) as u64),
            );
            for y in 0..n {
                for x in 0..n {
                    texels.push(pack(level, x, y));
                }
            }
        }
        let upload = Buffer::with_data(
            gpu,
            "ID texture upload",
            &texels,
            vk::BufferUsageFlags::TRANSFER_SRC,
        )?;
        let d = &gpu.device;
        gpu.one_time(|cmd| {
            upload_image_levels(d, cmd, &image, upload.raw, &regions, ImageUse::UNDEFINED)
        })?;
        drop(upload);
        let sampler = NearestSampler::new(gpu, lod_bias, levels as f32)?;
        Ok(IdTexture {
            image,
            sampler: sampler.raw,
            levels,
            _sampler: sampler,
        })
    }

    /// Bytes of texture memory (all levels).
    pub fn bytes(&self) -> u64 {
        let s = 1u64 << self.levels;
        (s * s * 4 * 4).div_ceil(3)
    }
}
