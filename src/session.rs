//! One solve, end to end: device, hierarchy, hemicube pass, solver, report. Every command
//! (solve, render, view, bench) and every GPU test builds its solve through [`Session::new`],
//! so a fix to the set-up lands once; [`Session`] also owns the validation check (a validation
//! message fails the run as [`Error::Validation`]) and reports what it really allocated.

use crate::error::{Error, Result};
use crate::radiosity::formfactor::{AcosMode, AcosTable};
use crate::radiosity::hemicube::{Hemicube, Shot};
use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::node::NodeId;
use crate::radiosity::report::Report;
use crate::radiosity::solver::{ShotRecord, SolveSettings, Solver};
use crate::scene::Scene;
use crate::solution::{Solution, SolutionError};
use crate::vk::hemicube::{HemicubeDesc, VkHemicube};
use crate::vk::{Gpu, GpuDesc};

/// What a finished solve leaves behind.
pub struct Solved {
    pub report: Report,
    pub hierarchy: Hierarchy,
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

/// Fails with [`Error::Validation`] when the device validates and its layer said anything
/// since the last check; `Ok` otherwise.
pub fn check_validation(gpu: &Gpu) -> Result<()> {
    let messages = gpu.take_messages();
    if gpu.validating() && !messages.is_empty() {
        return Err(Error::Validation {
            count: messages.len(),
            first: messages[0].clone(),
        });
    }
    Ok(())
}

/// A solve in progress on one device.
pub struct Session<'s> {
    gpu: Gpu,
    pub solver: Solver<'s, VkHemicube>,
}

impl<'s> Session<'s> {
    /// Checks `settings`, builds the hierarchy of `scene` (already cut by [`mesh`]), the
    /// hemicube pass with its ID texture, and the solver. No shot is taken.
    pub fn new(gpu: &Gpu, scene: &'s Scene, settings: &SolveSettings) -> Result<Session<'s>> {
        settings.validate()?;
        let hierarchy = Hierarchy::new(scene, &settings.hierarchy)?;
        let table = (settings.acos == AcosMode::Table).then(AcosTable::paper);
        let desc = HemicubeDesc {
            max_res: settings.max_res,
            texture_levels: settings.hierarchy.texture_levels(scene),
            depths: (0..hierarchy.polygon_count())
                .map(|p| hierarchy.depth(p))
                .collect(),
            lod_bias: settings.lod_bias,
            near_receiver: settings.near_receiver,
            acos_table: table.is_some(),
            acos_entries: table
                .as_ref()
                .map(|t| t.entries().to_vec())
                .unwrap_or_default(),
            acos_scale: table.as_ref().map(|t| t.scale() as f32).unwrap_or(0.0),
            floor_shader: settings.floor_shader,
            depth_prepass: settings.depth_prepass,
        };
        let hemicube = VkHemicube::new(gpu, scene, &desc)?;
        let solver = Solver::new(scene, hierarchy, hemicube, settings.clone())?;
        Ok(Session {
            gpu: gpu.clone(),
            solver,
        })
    }

    /// Renders one hemicube from the strongest emitter's root and discards it. lavapipe
    /// compiles a pipeline's shaders on its first draw (several ms), which a benchmark does
    /// not want in its first shot's time. Changes no state of the solve.
    pub fn warm_up(&mut self) -> Result<()> {
        let scene = self.solver.scene;
        let power = |p: &crate::scene::Polygon| p.emission.iter().sum::<f64>();
        let strongest = scene
            .polygons
            .iter()
            .enumerate()
            .filter(|(_, q)| q.is_emitter())
            .max_by(|a, b| power(a.1).total_cmp(&power(b.1)));
        if let Some((p, poly)) = strongest {
            let res = self.solver.settings.max_res;
            let shot = Shot::of_node(p, poly, NodeId::ROOT, poly.area, res);
            self.solver.hemicube_mut().render(&shot)?;
        }
        Ok(())
    }

    /// One shot (see [`Solver::step`]).
    pub fn step(&mut self) -> Result<Option<&ShotRecord>> {
        self.solver.step()
    }

    /// Shoots until a stop condition holds, calling `progress` after each shot.
    pub fn run(&mut self, progress: impl FnMut(&ShotRecord)) -> Result<()> {
        self.solver.run(progress)
    }

    /// The solver, for a caller that takes over its hierarchy.
    pub fn into_solver(self) -> Solver<'s, VkHemicube> {
        self.solver
    }

    /// Levels of the ID texture the hemicube pass allocated.
    pub fn texture_levels(&self) -> u8 {
        self.solver.hemicube().texture_levels()
    }

    /// The report of the solve as it stands (push-pull first for current radiosity).
    pub fn report(&self) -> Report {
        Report::new(&self.gpu.name, self.texture_levels(), &self.solver)
    }

    /// [`check_validation`] on this session's device.
    pub fn check_validation(&self) -> Result<()> {
        check_validation(&self.gpu)
    }

    /// The solve's state as a saved [`Solution`] (before [`Session::finish`]'s push-pull, so a
    /// resume continues it exactly).
    pub fn solution(&self) -> Solution {
        Solution::capture(&self.solver)
    }

    /// Continues the saved solve `solution` in this session, fresh from [`Session::new`] over
    /// the scene cut with the solution's settings: checks the scene's fingerprint and restores
    /// the hierarchy's and the solver's state.
    pub fn restore(&mut self, solution: &Solution) -> std::result::Result<(), SolutionError> {
        solution.restore_into(&mut self.solver)
    }

    /// Push-pulls every polygon, checks validation, and returns the report and hierarchy.
    pub fn finish(mut self) -> Result<Solved> {
        self.solver.finish();
        let report = self.report();
        self.check_validation()?;
        Ok(Solved {
            report,
            hierarchy: self.solver.hierarchy,
        })
    }
}

/// Solves `scene` on `gpu` to its stop condition and reports; `progress` sees every shot.
pub fn solve(
    gpu: &Gpu,
    scene: &Scene,
    settings: &SolveSettings,
    progress: impl FnMut(&ShotRecord),
) -> Result<Solved> {
    let mut session = Session::new(gpu, scene, settings)?;
    session.run(progress)?;
    session.finish()
}
