//! Buffers and images over gpu-allocator (`Buffer`, `Image`), and the hand-managed staging
//! buffer that receives one hemicube per shot (`Staging`). Each owner frees its memory and then
//! destroys its handle in `Drop`; they hold the [`Gpu`] so the device outlives them.

use super::{vk_err, Gpu};
use crate::error::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

fn allocate(
    gpu: &Gpu,
    what: &'static str,
    req: vk::MemoryRequirements,
    location: MemoryLocation,
    linear: bool,
) -> Result<Allocation> {
    let mut alloc = gpu.allocator.lock().map_err(|_| Error::Memory {
        what,
        msg: "allocator lock poisoned".into(),
    })?;
    alloc
        .allocate(&AllocationCreateDesc {
            name: what,
            requirements: req,
            location,
            linear,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        })
        .map_err(|e| Error::Memory {
            what,
            msg: e.to_string(),
        })
}

fn free(gpu: &Gpu, allocation: Allocation) {
    if let Ok(mut a) = gpu.allocator.lock() {
        let _ = a.free(allocation);
    }
}

/// A buffer with its allocation.
pub struct Buffer {
    pub raw: vk::Buffer,
    pub size: u64,
    allocation: Option<Allocation>,
    gpu: Gpu,
}

impl Buffer {
    /// A buffer of `size` bytes in `location`.
    pub fn new(
        gpu: &Gpu,
        what: &'static str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let info = vk::BufferCreateInfo::default()
            .size(size.max(4))
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let d = &gpu.device;
        let raw = unsafe { d.create_buffer(&info, None) }.map_err(vk_err("vkCreateBuffer"))?;
        let req = unsafe { d.get_buffer_memory_requirements(raw) };
        let allocation = match allocate(gpu, what, req, location, true) {
            Ok(a) => a,
            Err(e) => {
                unsafe { d.destroy_buffer(raw, None) };
                return Err(e);
            }
        };
        let buffer = Buffer {
            raw,
            size,
            allocation: Some(allocation),
            gpu: gpu.clone(),
        };
        let (memory, offset) = buffer_memory(&buffer);
        unsafe { d.bind_buffer_memory(raw, memory, offset) }
            .map_err(vk_err("vkBindBufferMemory"))?;
        Ok(buffer)
    }

    /// A host-visible buffer holding `data`.
    pub fn with_data<T: Copy>(
        gpu: &Gpu,
        what: &'static str,
        data: &[T],
        usage: vk::BufferUsageFlags,
    ) -> Result<Buffer> {
        let bytes = std::mem::size_of_val(data) as u64;
        let mut b = Buffer::new(gpu, what, bytes, usage, MemoryLocation::CpuToGpu)?;
        b.write(data)?;
        Ok(b)
    }

    /// Copies `data` into the mapped buffer.
    pub fn write<T: Copy>(&mut self, data: &[T]) -> Result<()> {
        let bytes = std::mem::size_of_val(data);
        let slice = self
            .allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .ok_or(Error::Memory {
                what: "buffer write",
                msg: "buffer is not host-visible".into(),
            })?;
        if bytes > slice.len() {
            return Err(Error::Memory {
                what: "buffer write",
                msg: format!("{bytes} bytes into {}", slice.len()),
            });
        }
        // SAFETY: T is Copy (plain data); the destination holds at least `bytes` bytes.
        unsafe {
            std::ptr::copy_nonoverlapping(data.as_ptr() as *const u8, slice.as_mut_ptr(), bytes)
        };
        Ok(())
    }
}

/// The device memory and offset of a buffer's allocation (present until Drop).
fn buffer_memory(buffer: &Buffer) -> (vk::DeviceMemory, u64) {
    buffer
        .allocation
        .as_ref()
        .map(|a| (unsafe { a.memory() }, a.offset()))
        .unwrap_or_default()
}

impl Drop for Buffer {
    fn drop(&mut self) {
        if let Some(a) = self.allocation.take() {
            free(&self.gpu, a);
        }
        unsafe { self.gpu.device.destroy_buffer(self.raw, None) };
    }
}

/// A view of a whole [`Buffer`] as a uniform texel buffer of `format` texels (the buffer must
/// have been made with `UNIFORM_TEXEL_BUFFER` usage and outlive the view).
pub struct TexelView {
    pub raw: vk::BufferView,
    gpu: Gpu,
}

impl TexelView {
    pub fn new(gpu: &Gpu, buffer: &Buffer, format: vk::Format) -> Result<TexelView> {
        let info = vk::BufferViewCreateInfo::default()
            .buffer(buffer.raw)
            .format(format)
            .offset(0)
            .range(vk::WHOLE_SIZE);
        let raw = unsafe { gpu.device.create_buffer_view(&info, None) }
            .map_err(vk_err("vkCreateBufferView"))?;
        Ok(TexelView {
            raw,
            gpu: gpu.clone(),
        })
    }
}

impl Drop for TexelView {
    fn drop(&mut self) {
        unsafe { self.gpu.device.destroy_buffer_view(self.raw, None) };
    }
}

/// A 2D image with its allocation and one view of all its mip levels.
pub struct Image {
    pub raw: vk::Image,
    pub view: vk::ImageView,
    pub format: vk::Format,
    pub extent: vk::Extent2D,
    pub mip_levels: u32,
    allocation: Option<Allocation>,
    gpu: Gpu,
}

impl Image {
    /// A device-local 2D image.
    pub fn new(
        gpu: &Gpu,
        what: &'static str,
        format: vk::Format,
        extent: vk::Extent2D,
        mip_levels: u32,
        usage: vk::ImageUsageFlags,
        aspect: vk::ImageAspectFlags,
    ) -> Result<Image> {
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D {
                width: extent.width,
                height: extent.height,
                depth: 1,
            })
            .mip_levels(mip_levels)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        let d = &gpu.device;
        let raw = unsafe { d.create_image(&info, None) }.map_err(|r| match r {
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => {
                Error::Memory {
                    what,
                    msg: format!("{}x{} image: {r:?}", extent.width, extent.height),
                }
            }
            r => vk_err("vkCreateImage")(r),
        })?;
        let req = unsafe { d.get_image_memory_requirements(raw) };
        let allocation = match allocate(gpu, what, req, MemoryLocation::GpuOnly, false) {
            Ok(a) => a,
            Err(e) => {
                unsafe { d.destroy_image(raw, None) };
                return Err(e);
            }
        };
        let mut image = Image {
            raw,
            view: vk::ImageView::null(),
            format,
            extent,
            mip_levels,
            allocation: Some(allocation),
            gpu: gpu.clone(),
        };
        let (memory, offset) = (unsafe { allocation_memory(&image) }, image_offset(&image));
        unsafe { d.bind_image_memory(raw, memory, offset) }.map_err(vk_err("vkBindImageMemory"))?;
        let view_info = vk::ImageViewCreateInfo::default()
            .image(raw)
            .view_type(vk::ImageViewType::TYPE_2D)
            .format(format)
            .subresource_range(vk::ImageSubresourceRange {
                aspect_mask: aspect,
                base_mip_level: 0,
                level_count: mip_levels,
                base_array_layer: 0,
                layer_count: 1,
            });
        image.view = unsafe { d.create_image_view(&view_info, None) }
            .map_err(vk_err("vkCreateImageView"))?;
        Ok(image)
    }
}

/// The device memory and offset of an image's allocation (always present until Drop).
unsafe fn allocation_memory(image: &Image) -> vk::DeviceMemory {
    image
        .allocation
        .as_ref()
        .map(|a| unsafe { a.memory() })
        .unwrap_or_default()
}

fn image_offset(image: &Image) -> u64 {
    image.allocation.as_ref().map(|a| a.offset()).unwrap_or(0)
}

impl Drop for Image {
    fn drop(&mut self) {
        unsafe {
            if self.view != vk::ImageView::null() {
                self.gpu.device.destroy_image_view(self.view, None);
            }
        }
        if let Some(a) = self.allocation.take() {
            free(&self.gpu, a);
        }
        unsafe { self.gpu.device.destroy_image(self.raw, None) };
    }
}

/// The read-back target: a transfer-destination buffer in its own `vkAllocateMemory` block,
/// host-visible and (where the device offers it) host-cached so the CPU's pass over every pixel
/// reads cached memory, persistently mapped for the buffer's whole life.
pub struct Staging {
    pub raw: vk::Buffer,
    pub size: u64,
    memory: vk::DeviceMemory,
    mapped: *const u8,
    coherent: bool,
    gpu: Gpu,
}

// SAFETY: the mapped pointer is only read through &self after a fence wait.
unsafe impl Send for Staging {}

impl Staging {
    pub fn new(gpu: &Gpu, size: u64) -> Result<Staging> {
        let d = &gpu.device;
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(vk::BufferUsageFlags::TRANSFER_DST)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = unsafe { d.create_buffer(&info, None) }.map_err(vk_err("vkCreateBuffer"))?;
        let req = unsafe { d.get_buffer_memory_requirements(raw) };
        let cached = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_CACHED;
        let visible =
            vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let Some(type_index) = gpu
            .memory_type(req.memory_type_bits, cached)
            .or_else(|| gpu.memory_type(req.memory_type_bits, visible))
        else {
            unsafe { d.destroy_buffer(raw, None) };
            return Err(Error::Memory {
                what: "staging buffer",
                msg: "no host-visible memory type".into(),
            });
        };
        let coherent = gpu.memory_properties.memory_types[type_index as usize]
            .property_flags
            .contains(vk::MemoryPropertyFlags::HOST_COHERENT);
        let alloc_info = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(type_index);
        let memory = match unsafe { d.allocate_memory(&alloc_info, None) } {
            Ok(m) => m,
            Err(r) => {
                unsafe { d.destroy_buffer(raw, None) };
                return Err(Error::Memory {
                    what: "staging buffer",
                    msg: format!("{} bytes: {r:?}", req.size),
                });
            }
        };
        let result = unsafe { d.bind_buffer_memory(raw, memory, 0) }
            .map_err(vk_err("vkBindBufferMemory"))
            .and_then(|_| {
                unsafe { d.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
                    .map_err(vk_err("vkMapMemory"))
            });
        match result {
            Ok(ptr) => Ok(Staging {
                raw,
                size,
                memory,
                mapped: ptr as *const u8,
                coherent,
                gpu: gpu.clone(),
            }),
            Err(e) => {
                unsafe {
                    d.destroy_buffer(raw, None);
                    d.free_memory(memory, None);
                }
                Err(e)
            }
        }
    }

    /// The first `bytes` bytes, made visible to the host. Call only after the copy's fence.
    pub fn read(&self, bytes: u64) -> Result<&[u8]> {
        let bytes = bytes.min(self.size);
        if !self.coherent {
            let range = vk::MappedMemoryRange::default()
                .memory(self.memory)
                .offset(0)
                .size(vk::WHOLE_SIZE);
            unsafe { self.gpu.device.invalidate_mapped_memory_ranges(&[range]) }
                .map_err(vk_err("vkInvalidateMappedMemoryRanges"))?;
        }
        // SAFETY: mapped for the buffer's life, at least `size` bytes; the GPU finished writing.
        Ok(unsafe { std::slice::from_raw_parts(self.mapped, bytes as usize) })
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        unsafe {
            let d = &self.gpu.device;
            d.unmap_memory(self.memory);
            d.destroy_buffer(self.raw, None);
            d.free_memory(self.memory, None);
        }
    }
}
