//! Instance, physical-device choice, logical device, queue, command pool, allocator, and the
//! validation layer's message collector. [`Gpu`] is the single shared owner; its `Drop` waits
//! for idle, drops the allocator, then destroys the device and instance, in that order.

use super::vk_err;
use crate::error::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to create the context.
#[derive(Clone, Debug, Default)]
pub struct GpuDesc {
    /// Enable VK_LAYER_KHRONOS_validation and collect its warnings and errors.
    pub validate: bool,
    /// Pick the first device whose name contains this (case-insensitive); else the env var
    /// `MIPRAD_DEVICE`; else the first discrete GPU, integrated GPU, virtual GPU, then CPU.
    pub device_name: Option<String>,
}

/// Extensions beyond the headless set, e.g. a window surface's (`VK_KHR_surface` and its
/// platform's) and `VK_KHR_swapchain`. Default: none, the headless context.
#[derive(Clone, Debug, Default)]
pub struct GpuExtensions {
    pub instance: Vec<&'static CStr>,
    pub device: Vec<&'static CStr>,
}

/// The shared device owner.
pub type Gpu = Arc<GpuShared>;

/// Everything that must live as long as any resource: see the module doc.
pub struct GpuShared {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub command_pool: vk::CommandPool,
    pub allocator: ManuallyDrop<Mutex<Allocator>>,
    pub properties: vk::PhysicalDeviceProperties,
    pub memory_properties: vk::PhysicalDeviceMemoryProperties,
    /// Device name as the driver reports it.
    pub name: String,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    // Boxed so the callback's user-data pointer stays valid for the messenger's life.
    messages: Box<Messages>,
}

/// Validation messages of severity warning or error, in arrival order.
#[derive(Default)]
struct Messages(Mutex<Vec<String>>);

/// Driver messages known to be false alarms, each matched on its whole distinctive text so
/// that nothing else goes uncollected. Mesa 22.3's SPIR-V front end (its `vk_nir.c`, message
/// type general, not the validation layer) warns "Decoration not allowed on struct members"
/// on the `Invariant` member decoration glslang gives `gl_Position` for `invariant
/// gl_Position` (`shaders/hemicube.vert`), and applies the decoration all the same through
/// its variable pass; later Mesa drops the warning.
const FALSE_ALARMS: &[&str] = &["Decoration not allowed on struct members: SpvDecorationInvariant"];

/// Whether a message's text is one of the [`FALSE_ALARMS`].
fn false_alarm(text: &str) -> bool {
    FALSE_ALARMS.iter().any(|f| text.contains(f))
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    let important = severity.intersects(
        vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
            | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
    );
    if important && !data.is_null() && !user.is_null() {
        // SAFETY: the loader passes valid callback data; `user` is the boxed Messages that
        // outlives the messenger (destroyed in GpuShared::drop before the box).
        let text = unsafe {
            let d = &*data;
            if d.p_message.is_null() {
                String::from("(no message)")
            } else {
                CStr::from_ptr(d.p_message).to_string_lossy().into_owned()
            }
        };
        if false_alarm(&text) {
            return vk::FALSE;
        }
        let messages = unsafe { &*(user as *const Messages) };
        if let Ok(mut m) = messages.0.lock() {
            m.push(format!("{severity:?}: {text}"));
        }
    }
    vk::FALSE
}

impl GpuShared {
    /// Creates the context. Errors: no loader, missing layer, no device, any failed call.
    pub fn new(desc: &GpuDesc) -> Result<Gpu> {
        Self::with_extensions(desc, &GpuExtensions::default())
    }

    /// [`GpuShared::new`] with `extra` extensions enabled; a missing one is an error naming it.
    pub fn with_extensions(desc: &GpuDesc, extra: &GpuExtensions) -> Result<Gpu> {
        // SAFETY: loading the system Vulkan loader; failure is reported, not assumed.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::NoLoader(e.to_string()))?;
        let mut layers = Vec::new();
        let mut extensions = Vec::new();
        if desc.validate {
            let available = unsafe { entry.enumerate_instance_layer_properties() }
                .map_err(vk_err("vkEnumerateInstanceLayerProperties"))?;
            let found = available.iter().any(|l| {
                l.layer_name_as_c_str()
                    .map(|n| n == VALIDATION_LAYER)
                    .unwrap_or(false)
            });
            if !found {
                return Err(Error::NoValidationLayer);
            }
            layers.push(VALIDATION_LAYER.as_ptr());
            extensions.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        if !extra.instance.is_empty() {
            let available = unsafe { entry.enumerate_instance_extension_properties(None) }
                .map_err(vk_err("vkEnumerateInstanceExtensionProperties"))?;
            for &want in &extra.instance {
                if !has_extension(&available, want) {
                    return Err(Error::NoDevice(format!(
                        "the Vulkan instance lacks {}",
                        want.to_string_lossy()
                    )));
                }
                extensions.push(want.as_ptr());
            }
        }
        let app = vk::ApplicationInfo::default()
            .application_name(c"miprad")
            .api_version(vk::API_VERSION_1_2);
        let messages = Box::new(Messages::default());
        let mut debug_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                    | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                    | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(debug_callback))
            .user_data(&*messages as *const Messages as *mut c_void);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        if desc.validate {
            // Also catches messages from instance creation itself.
            info = info.push_next(&mut debug_info);
        }
        let instance = unsafe { entry.create_instance(&info, None) }.map_err(|r| match r {
            vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::NoDevice(
                "no Vulkan driver is installed (apt-get install mesa-vulkan-drivers)".into(),
            ),
            r => vk_err("vkCreateInstance")(r),
        })?;
        // From here on, `Partial` destroys what exists if a later step fails.
        let mut partial = Partial {
            instance: Some(instance.clone()),
            debug: None,
        };
        if desc.validate {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let messenger = unsafe { loader.create_debug_utils_messenger(&debug_info, None) }
                .map_err(vk_err("vkCreateDebugUtilsMessengerEXT"))?;
            partial.debug = Some((loader, messenger));
        }

        let wanted = desc.device_name.clone().or_else(|| {
            std::env::var("MIPRAD_DEVICE")
                .ok()
                .filter(|s| !s.is_empty())
        });
        let (physical, queue_family, properties) = choose_device(&instance, wanted.as_deref())?;
        let name = properties
            .device_name_as_c_str()
            .map(|c| c.to_string_lossy().into_owned())
            .unwrap_or_else(|_| "unknown device".into());

        let features = unsafe { instance.get_physical_device_features(physical) };
        if features.shader_clip_distance == vk::FALSE {
            return Err(Error::NoDevice(format!("{name} lacks shaderClipDistance")));
        }
        let enabled = vk::PhysicalDeviceFeatures::default().shader_clip_distance(true);
        let available = unsafe { instance.enumerate_device_extension_properties(physical) }
            .map_err(vk_err("vkEnumerateDeviceExtensionProperties"))?;
        for &want in &extra.device {
            if !has_extension(&available, want) {
                return Err(Error::NoDevice(format!(
                    "{name} lacks {}",
                    want.to_string_lossy()
                )));
            }
        }
        let device_extensions: Vec<*const std::ffi::c_char> =
            extra.device.iter().map(|e| e.as_ptr()).collect();
        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&device_extensions)
            .enabled_features(&enabled);
        let device = unsafe { instance.create_device(physical, &device_info, None) }
            .map_err(vk_err("vkCreateDevice"))?;
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        let command_pool = match unsafe { device.create_command_pool(&pool_info, None) } {
            Ok(p) => p,
            Err(r) => {
                unsafe { device.destroy_device(None) };
                return Err(vk_err("vkCreateCommandPool")(r));
            }
        };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                unsafe {
                    device.destroy_command_pool(command_pool, None);
                    device.destroy_device(None);
                }
                return Err(Error::Memory {
                    what: "allocator",
                    msg: e.to_string(),
                });
            }
        };
        let memory_properties = unsafe { instance.get_physical_device_memory_properties(physical) };
        let debug = partial.debug.take();
        partial.instance = None;
        Ok(Arc::new(GpuShared {
            entry,
            instance,
            physical,
            device,
            queue,
            queue_family,
            command_pool,
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            properties,
            memory_properties,
            name,
            debug,
            messages,
        }))
    }

    /// Takes the validation warnings and errors collected so far.
    pub fn take_messages(&self) -> Vec<String> {
        self.messages
            .0
            .lock()
            .map(|mut m| std::mem::take(&mut *m))
            .unwrap_or_default()
    }

    /// True when the validation layer is active.
    pub fn validating(&self) -> bool {
        self.debug.is_some()
    }

    /// The device's limits.
    pub fn limits(&self) -> &vk::PhysicalDeviceLimits {
        &self.properties.limits
    }

    /// Index of a memory type with `flags` among `type_bits`.
    pub fn memory_type(&self, type_bits: u32, flags: vk::MemoryPropertyFlags) -> Option<u32> {
        let mp = &self.memory_properties;
        (0..mp.memory_type_count).find(|&i| {
            type_bits & (1 << i) != 0 && mp.memory_types[i as usize].property_flags.contains(flags)
        })
    }

    /// Records commands into a one-time command buffer, submits it and waits.
    pub fn one_time(&self, record: impl FnOnce(vk::CommandBuffer)) -> Result<()> {
        let d = &self.device;
        let info = vk::CommandBufferAllocateInfo::default()
            .command_pool(self.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        let cmd = unsafe { d.allocate_command_buffers(&info) }
            .map_err(vk_err("vkAllocateCommandBuffers"))?[0];
        let result = (|| {
            let begin = vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            unsafe { d.begin_command_buffer(cmd, &begin) }
                .map_err(vk_err("vkBeginCommandBuffer"))?;
            record(cmd);
            unsafe { d.end_command_buffer(cmd) }.map_err(vk_err("vkEndCommandBuffer"))?;
            let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
                .map_err(vk_err("vkCreateFence"))?;
            let cmds = [cmd];
            let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
            let r = unsafe { d.queue_submit(self.queue, &submit, fence) }
                .map_err(vk_err("vkQueueSubmit"))
                .and_then(|_| {
                    unsafe { d.wait_for_fences(&[fence], true, u64::MAX) }
                        .map_err(vk_err("vkWaitForFences"))
                });
            unsafe { d.destroy_fence(fence, None) };
            r
        })();
        unsafe { d.free_command_buffers(self.command_pool, &[cmd]) };
        result
    }
}

impl Drop for GpuShared {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_command_pool(self.command_pool, None);
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// Destroys a half-built instance when `GpuShared::new` fails part-way.
struct Partial {
    instance: Option<ash::Instance>,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        unsafe {
            if let Some((loader, m)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            if let Some(i) = self.instance.take() {
                i.destroy_instance(None);
            }
        }
    }
}

/// True when `want` is among `available`.
fn has_extension(available: &[vk::ExtensionProperties], want: &CStr) -> bool {
    available.iter().any(|e| {
        e.extension_name_as_c_str()
            .map(|n| n == want)
            .unwrap_or(false)
    })
}

fn choose_device(
    instance: &ash::Instance,
    wanted: Option<&str>,
) -> Result<(vk::PhysicalDevice, u32, vk::PhysicalDeviceProperties)> {
    let devices = unsafe { instance.enumerate_physical_devices() }
        .map_err(vk_err("vkEnumeratePhysicalDevices"))?;
    let mut candidates = Vec::new();
    for pd in devices {
        let props = unsafe { instance.get_physical_device_properties(pd) };
        let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
        let Some(family) = families.iter().position(|f| {
            f.queue_flags.contains(vk::QueueFlags::GRAPHICS) && f.timestamp_valid_bits > 0
        }) else {
            continue;
        };
        let name = props
            .device_name_as_c_str()
            .map(|c| c.to_string_lossy().into_owned())
            .unwrap_or_default();
        candidates.push((pd, family as u32, props, name));
    }
    if candidates.is_empty() {
        return Err(Error::NoDevice(
            "no device with a graphics queue and timestamps (install mesa-vulkan-drivers for lavapipe)".into(),
        ));
    }
    if let Some(w) = wanted {
        let w_lower = w.to_lowercase();
        return candidates
            .into_iter()
            .find(|c| c.3.to_lowercase().contains(&w_lower))
            .map(|c| (c.0, c.1, c.2))
            .ok_or_else(|| Error::NoDevice(format!("no device name contains {w:?}")));
    }
    let rank = |t: vk::PhysicalDeviceType| match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    };
    candidates.sort_by_key(|c| rank(c.2.device_type));
    let c = candidates.swap_remove(0);
    Ok((c.0, c.1, c.2))
}

/// Names of all devices, for `miprad devices` and error messages.
pub fn list_devices() -> Result<Vec<String>> {
    let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::NoLoader(e.to_string()))?;
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_2);
    let info = vk::InstanceCreateInfo::default().application_info(&app);
    let instance =
        unsafe { entry.create_instance(&info, None) }.map_err(vk_err("vkCreateInstance"))?;
    let names = unsafe { instance.enumerate_physical_devices() }
        .map_err(vk_err("vkEnumeratePhysicalDevices"))
        .map(|devs| {
            devs.iter()
                .map(|&pd| {
                    let p = unsafe { instance.get_physical_device_properties(pd) };
                    let n = p
                        .device_name_as_c_str()
                        .map(|c| c.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    format!("{n} ({:?})", p.device_type)
                })
                .collect()
        });
    unsafe { instance.destroy_instance(None) };
    names
}

#[cfg(test)]
mod tests {
    use super::false_alarm;

    #[test]
    fn only_the_named_false_alarm_is_dropped() {
        let mesa = "SPIR-V offset 700: SPIR-V WARNING:\n    Decoration not allowed on struct members: SpvDecorationInvariant\n    700 bytes into the SPIR-V binary";
        assert!(false_alarm(mesa));
        assert!(!false_alarm(
            "SPIR-V WARNING: Decoration not allowed on struct members: SpvDecorationRestrict"
        ));
        assert!(!false_alarm(
            "Validation Error: [ VUID-vkCmdDraw-None-02859 ]"
        ));
    }
}
