//! One solve, end to end: device, hierarchy, hemicube pass, solver, report. Shared by the CLI,
//! the tests and the benchmarks so they all measure the same path.

use crate::error::{Error, Result};
use crate::radiosity::formfactor::{AcosMode, AcosTable};
use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::report::Report;
use crate::radiosity::solver::{ShotRecord, SolveSettings, Solver};
use crate::scene::Scene;
use crate::vk::hemicube::{HemicubeDesc, VkHemicube};
use crate::vk::{Gpu, GpuDesc};

/// What a solve leaves behind.
pub struct Solved {
    pub report: Report,
    pub hierarchy: Hierarchy,
    /// Validation warnings and errors seen during the solve (empty without `--validate`).
    pub validation: Vec<String>,
}

/// The scene the solver, the renderer and the reference work on: `scene` with its elongated
/// quads cut into near-square pieces by the hierarchy settings' rule
/// ([`Scene::split_elongated`]: aspect above `max_aspect`, pieces no shorter than
/// `patch_size`). Every command applies it once, after loading, so solve, render, view and
/// bench see the same polygons.
pub fn mesh(scene: &Scene, settings: &SolveSettings) -> Scene {
    let h = &settings.hierarchy;
    scene.split_elongated(h.max_aspect, h.patch_size)
}

/// Creates the device (see [`GpuDesc`]).
pub fn open_gpu(desc: &GpuDesc) -> Result<Gpu> {
    crate::vk::context::GpuShared::new(desc)
}

/// The hemicube pass for a scene and its hierarchy.
pub fn hemicube_for(
    gpu: &Gpu,
    scene: &Scene,
    hierarchy: &Hierarchy,
    settings: &SolveSettings,
) -> Result<VkHemicube> {
    let depths = (0..hierarchy.polygon_count())
        .map(|p| hierarchy.depth(p))
        .collect();
    let table = (settings.acos == AcosMode::Table).then(AcosTable::paper);
    let desc = HemicubeDesc {
        max_res: settings.max_res,
        // Only as large as the deepest polygon needs; the full --max-level without leave-out.
        texture_levels: if settings.hierarchy.leave_out {
            hierarchy.max_depth()
        } else {
            settings.hierarchy.max_level
        },
        depths,
        lod_bias: settings.lod_bias,
        acos_table: table.is_some(),
        acos_entries: table
            .as_ref()
            .map(|t| t.entries().to_vec())
            .unwrap_or_default(),
        acos_scale: table.as_ref().map(|t| t.scale() as f32).unwrap_or(0.0),
        floor_shader: settings.floor_shader,
    };
    VkHemicube::new(gpu, scene, &desc)
}

/// Solves `scene` on `gpu` and reports; `progress` sees every shot.
pub fn solve(
    gpu: &Gpu,
    scene: &Scene,
    settings: &SolveSettings,
    progress: impl FnMut(&ShotRecord),
) -> Result<Solved> {
    settings.validate()?;
    let hierarchy = Hierarchy::new(scene, &settings.hierarchy)?;
    let levels = if settings.hierarchy.leave_out {
        hierarchy.max_depth()
    } else {
        settings.hierarchy.max_level
    };
    let hemicube = hemicube_for(gpu, scene, &hierarchy, settings)?;
    let mut solver = Solver::new(scene, hierarchy, hemicube, settings.clone())?;
    solver.run(progress)?;
    solver.finish();
    let report = Report::new(&gpu.name, levels, &solver);
    let validation = gpu.take_messages();
    if gpu.validating() && !validation.is_empty() {
        return Err(Error::Vk {
            call: "validation layer",
            code: format!("{} message(s), first: {}", validation.len(), validation[0]),
        });
    }
    Ok(Solved {
        report,
        hierarchy: solver.hierarchy,
        validation,
    })
}
