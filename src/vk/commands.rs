//! A primary command buffer and the fence of its submission, re-recorded for every frame or shot.
//!
//! Invariant: at most one submission of the buffer is in flight, and it is waited on
//! ([`Commands::wait`]) before the buffer is recorded again or anything it uses is touched. The
//! owner's `Drop` waits for the device to go idle before this one's runs, so the fence and the
//! buffer are never destroyed in flight.

use super::{vk_err, Gpu};
use crate::error::Result;
use ash::vk;

/// The command buffer (from the device's pool) and its fence.
pub(crate) struct Commands {
    pub cmd: vk::CommandBuffer,
    pub fence: vk::Fence,
    gpu: Gpu,
}

impl Commands {
    pub(crate) fn new(gpu: &Gpu) -> Result<Commands> {
        // Null handles are skipped by Drop, so a failure below releases what exists.
        let mut this = Commands {
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            gpu: gpu.clone(),
        };
        let d = &gpu.device;
        let info = vk::CommandBufferAllocateInfo::default()
            .command_pool(gpu.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        this.cmd = unsafe { d.allocate_command_buffers(&info) }
            .map_err(vk_err("vkAllocateCommandBuffers"))?[0];
        this.fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
            .map_err(vk_err("vkCreateFence"))?;
        Ok(this)
    }

    /// Resets the buffer and begins a one-time-submit recording into it. The previous
    /// submission must have been waited on.
    pub(crate) fn begin(&self) -> Result<vk::CommandBuffer> {
        let d = &self.gpu.device;
        unsafe {
            d.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty())
                .map_err(vk_err("vkResetCommandBuffer"))?;
            let begin = vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            d.begin_command_buffer(self.cmd, &begin)
                .map_err(vk_err("vkBeginCommandBuffer"))?;
        }
        Ok(self.cmd)
    }

    /// Ends the recording.
    pub(crate) fn end(&self) -> Result<()> {
        unsafe { self.gpu.device.end_command_buffer(self.cmd) }
            .map_err(vk_err("vkEndCommandBuffer"))
    }

    /// Submits the recording alone (no semaphores) with the fence and waits for it.
    pub(crate) fn submit_and_wait(&self) -> Result<()> {
        self.submit()?;
        self.wait()
    }

    /// Submits the recording alone (no semaphores) with the fence; [`Commands::wait`] before
    /// recording again.
    pub(crate) fn submit(&self) -> Result<()> {
        let cmds = [self.cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        unsafe {
            self.gpu
                .device
                .queue_submit(self.gpu.queue, &submit, self.fence)
                .map_err(vk_err("vkQueueSubmit"))
        }
    }

    /// Waits for the submission that signals the fence, then resets the fence for the next.
    pub(crate) fn wait(&self) -> Result<()> {
        let d = &self.gpu.device;
        unsafe {
            d.wait_for_fences(&[self.fence], true, u64::MAX)
                .map_err(vk_err("vkWaitForFences"))?;
            d.reset_fences(&[self.fence])
                .map_err(vk_err("vkResetFences"))?;
        }
        Ok(())
    }
}

impl Drop for Commands {
    fn drop(&mut self) {
        let d = &self.gpu.device;
        unsafe {
            if self.fence != vk::Fence::null() {
                d.destroy_fence(self.fence, None);
            }
            if self.cmd != vk::CommandBuffer::null() {
                d.free_command_buffers(self.gpu.command_pool, &[self.cmd]);
            }
        }
    }
}
