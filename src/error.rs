//! One error type for the library. User-input errors carry a location; Vulkan errors name the
//! call. `main.rs` prints `Display` of these as the one error line and exits non-zero.

use std::path::PathBuf;

/// Every failure the library can report.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A problem in a scene file, at a line (1-based) where one is known.
    #[error("{}{}: {msg}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Scene {
        file: PathBuf,
        line: Option<usize>,
        msg: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        // Shown in the message itself, so not also chained as a source (printed once).
        source: std::io::Error,
    },
    /// A setting out of its range, or settings that contradict each other. `setting` names the
    /// library's field; the command line maps it to its flag.
    #[error("invalid setting {}: {msg}", setting.name())]
    Setting { setting: Setting, msg: String },
    /// Two inputs that must describe the same scene do not (a programming error of the caller).
    #[error("mismatched inputs: {0}")]
    Mismatch(String),
    /// The validation layer reported messages during a run that asked for it.
    #[error("validation layer: {count} message(s), first: {first}")]
    Validation { count: usize, first: String },
    /// More polygons or nodes than the ID encoding holds exactly.
    #[error("ID encoding limit exceeded: {0}")]
    IdLimit(String),
    /// The Vulkan loader could not be opened.
    #[error("cannot load the Vulkan loader (libvulkan.so.1): {0}; install libvulkan1 and mesa-vulkan-drivers")]
    NoLoader(String),
    /// No usable Vulkan device.
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    /// Validation was requested but the layer is missing.
    #[error("validation requested but VK_LAYER_KHRONOS_validation is not installed (apt-get install vulkan-validationlayers)")]
    NoValidationLayer,
    /// A Vulkan call failed; `code` is the `VkResult` name.
    #[error("Vulkan call {call} failed: {code}")]
    Vk { call: &'static str, code: String },
    /// Device or host memory could not be allocated.
    #[error("memory allocation failed for {what}: {msg}")]
    Memory { what: &'static str, msg: String },
    /// A device limit the run would exceed.
    #[error("device limit: {0}")]
    DeviceLimit(String),
    /// A solution file (`.mrad`) that cannot be used: not a solution, another format version,
    /// truncated, corrupt, or made for another scene; `problem` says which and what differs.
    #[error("solution {}: {problem}", path.display())]
    Solution {
        path: PathBuf,
        problem: crate::solution::SolutionError,
    },
    /// Output could not be produced (bad path, unknown format).
    #[error("output {}: {msg}", path.display())]
    Output { path: PathBuf, msg: String },
    /// A trace-event file (`--trace`) that cannot be drawn: not JSON, a span without the
    /// fields `--trace` writes, or no span in the shots asked for.
    #[error("trace {}: {msg}", path.display())]
    Trace { path: PathBuf, msg: String },
}

/// The settings a [`Error::Setting`] can name: fields of the library's settings structs
/// ([`crate::radiosity::solver::SolveSettings`], [`crate::radiosity::hierarchy::HierarchySettings`],
/// [`crate::render::RenderSettings`], [`crate::reference::ReferenceSettings`], the bench's).
/// Stable identifiers: [`Setting::name`] is the field's name, never a command-line flag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    MaxRes,
    MinRes,
    LodBias,
    NearReceiver,
    Until,
    Tolerance,
    Shots,
    Acceleration,
    PatchSize,
    MaxLevel,
    MaxAspect,
    ShooterSize,
    MinPowerFraction,
    StrongFraction,
    NearFraction,
    RefineLinks,
    RefineStrong,
    Batch,
    Camera,
    ImageSize,
    Ambient,
    Exposure,
    ReferenceLevel,
    ReferenceRays,
    ReferenceTolerance,
    ReferencePaths,
    ReferenceNoise,
    BenchSweep,
    BenchMaxShots,
    BudgetRepeats,
    DifferenceScale,
}

impl Setting {
    /// The field's name in `snake_case`.
    pub fn name(self) -> &'static str {
        match self {
            Setting::MaxRes => "max_res",
            Setting::MinRes => "min_res",
            Setting::LodBias => "lod_bias",
            Setting::NearReceiver => "near_receiver",
            Setting::Until => "until",
            Setting::Tolerance => "tolerance",
            Setting::Shots => "shots",
            Setting::Acceleration => "acceleration",
            Setting::PatchSize => "patch_size",
            Setting::MaxLevel => "max_level",
            Setting::MaxAspect => "max_aspect",
            Setting::ShooterSize => "shooter_size",
            Setting::MinPowerFraction => "min_power_fraction",
            Setting::StrongFraction => "strong_fraction",
            Setting::NearFraction => "near_fraction",
            Setting::RefineLinks => "refine_links",
            Setting::RefineStrong => "refine_strong",
            Setting::Batch => "batch",
            Setting::Camera => "camera",
            Setting::ImageSize => "image_size",
            Setting::Ambient => "ambient",
            Setting::Exposure => "exposure",
            Setting::ReferenceLevel => "reference_level",
            Setting::ReferenceRays => "reference_rays",
            Setting::ReferenceTolerance => "reference_tolerance",
            Setting::ReferencePaths => "reference_paths",
            Setting::ReferenceNoise => "reference_noise",
            Setting::BenchSweep => "bench_sweep",
            Setting::BenchMaxShots => "bench_max_shots",
            Setting::BudgetRepeats => "budget_repeats",
            Setting::DifferenceScale => "difference_scale",
        }
    }
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// A scene error at a 1-based line.
    pub fn scene(file: impl Into<PathBuf>, line: Option<usize>, msg: impl Into<String>) -> Error {
        Error::Scene {
            file: file.into(),
            line,
            msg: msg.into(),
        }
    }

    /// A setting error.
    pub fn setting(setting: Setting, msg: impl Into<String>) -> Error {
        Error::Setting {
            setting,
            msg: msg.into(),
        }
    }
}

/// A vector of `n` copies of `value`, or [`Error::Memory`] naming `what` when the host cannot
/// allocate it (a plain `vec!` would abort the process).
pub fn try_vec<T: Clone>(n: usize, value: T, what: &'static str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|e| Error::Memory {
        what,
        msg: format!("{n} elements of {} bytes: {e}", std::mem::size_of::<T>()),
    })?;
    v.resize(n, value);
    Ok(v)
}
