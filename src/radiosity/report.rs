//! The run report (JSON, written atomically) and the timing table printed at the end of a run,
//! in the paper's terms: form factors (raster + readback) against the hierarchy work.

use crate::error::{Error, Result};
use crate::radiosity::decode::LINK_LEVELS;
use crate::radiosity::hemicube::Hemicube;
use crate::radiosity::solver::{
    Acceleration, ShotRecord, SolveSettings, Solver, StageTimes, StopReason,
};
use crate::scene::{Rgb, Warning, WarningKind};
use serde::Serialize;
use std::path::Path;

/// A warning when shots were taken, the scene has reflecting surfaces, and none of the light
/// arrived (usually faces wound the wrong way: they are one-sided, front counter-clockwise).
fn no_light_reached<H: Hemicube>(solver: &Solver<'_, H>) -> Option<Warning> {
    let h = &solver.hierarchy;
    let reflected: f64 = h.reflected_power().iter().sum();
    let any_reflector = solver.scene.polygons.iter().any(|p| p.is_reflector());
    (!solver.history.is_empty() && any_reflector && reflected == 0.0).then(|| {
        Warning::new(
            WarningKind::NoLightReached,
            format!(
                "no light reached any reflecting surface in {} shots: check the faces' winding (one-sided, front = counter-clockwise seen from the front)",
                solver.history.len()
            ),
        )
    })
}

/// A warning when the safety cap on shots ended the solve before the error tolerance.
fn unconverged<H: Hemicube>(solver: &Solver<'_, H>) -> Option<Warning> {
    (solver.stop_reason() == Some(StopReason::ShotCap)).then(|| {
        let e = solver.error_estimate().into_iter().fold(0.0, f64::max);
        Warning::new(
            WarningKind::Unconverged,
            format!(
                "stopped at the {}-shot cap with an estimated error of {:.2} %: not converged; ask for more with --shots N",
                solver.history.len(),
                100.0 * e
            ),
        )
    })
}

/// `|sent - received - escaped| / |sent|`, channels summed, of one shot.
pub fn closure_error(r: &ShotRecord) -> f64 {
    let sent: f64 = r.sent.iter().map(|v| v.abs()).sum();
    if sent == 0.0 {
        return 0.0;
    }
    let off: f64 = (0..3)
        .map(|k| (r.sent[k] - r.received[k] - r.escaped[k]).abs())
        .sum();
    off / sent
}

#[derive(Clone, Debug, Serialize)]
pub struct SceneStats {
    pub name: String,
    /// Polygons solved: those of the scene file, elongated quads cut into pieces.
    pub polygons: usize,
    /// Polygons before the cut ([`crate::scene::Scene::split_elongated`]).
    pub source_polygons: usize,
    /// How many of those were cut.
    pub split_polygons: usize,
    pub nodes: usize,
    pub leaves: usize,
    /// Finest level of the shared ID texture.
    pub texture_levels: u8,
}

#[derive(Clone, Debug, Serialize)]
pub struct Power {
    pub emitted: Rgb,
    /// `sum A B` over the leaves: emitted plus reflected.
    pub total: Rgb,
    pub unshot: Rgb,
}

#[derive(Clone, Debug, Serialize)]
pub struct ObjectResult {
    pub name: String,
    pub area: f64,
    pub mean_radiosity: Rgb,
}

/// What a [`LeftOut`] entry counts: a stable identifier for scripts (`what` is prose).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LeftOutKind {
    /// Polygon draws culled before the draw (behind the shooter's plane).
    CulledDraws,
    /// Hemicube faces that saw no geometry.
    EmptyFaces,
    /// Partial-occlusion passes of shots that provably see no occluder.
    OcclusionPasses,
    /// Updates to receivers of reflectance 0.
    BlackUpdates,
    /// Hierarchy below the root of polygons that neither reflect nor emit.
    InertHierarchy,
    /// The CPU cost of these decisions (a negative saving).
    CullCost,
}

/// One item a run skipped (leave-out; none with it off).
#[derive(Clone, Debug, Serialize)]
pub struct LeftOut {
    pub kind: LeftOutKind,
    pub what: String,
    pub count: u64,
    /// Bytes or seconds saved where measurable, with its unit in `unit`.
    pub saved: Option<f64>,
    pub unit: Option<String>,
}

/// How a solve ended.
#[derive(Clone, Debug, Serialize)]
pub struct StopInfo {
    /// `None` while the solve could still go on (a report of a solve in progress).
    pub reason: Option<StopReason>,
    /// [`Solver::error_estimate`] per channel at the end.
    pub error_estimate: Rgb,
    /// The measured return fraction per channel ([`Solver::return_fraction`]).
    pub return_fraction: Rgb,
    /// Largest `|sent - received - escaped| / |sent|` over the shots (round-off with closure).
    pub max_closure_error: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub device: String,
    pub scene: SceneStats,
    pub settings: SolveSettings,
    pub shots: usize,
    pub unshot_fraction: f64,
    /// Why the solve stopped and how far from converged it is.
    pub stop: StopInfo,
    /// With relaxation possible (auto or relax): the over-relaxation factor the next shot
    /// would use, per channel (1 where the scene is not stiff).
    pub relax_omega: Option<Rgb>,
    pub power: Power,
    pub timing_s: StageTimes,
    /// `timing_s` divided by the number of shots.
    pub per_shot_s: StageTimes,
    pub push_pulls: u64,
    pub push_pulls_skipped: u64,
    /// Shots taken again from their node's centre because from its power's centroid they saw
    /// almost no receiver ([`Solver::recentred_shots`]; this run's, not a resumed solve's
    /// earlier ones).
    pub recentred_shots: u64,
    /// The links of every shot by the linked node's level (index 0 the roots), summed over the
    /// history: how the mip selection spread the receivers over the quadtree levels (shots
    /// restored from a saved solution count nothing here).
    pub links_by_level: [usize; LINK_LEVELS],
    pub objects: Vec<ObjectResult>,
    pub left_out: Vec<LeftOut>,
    pub warnings: Vec<Warning>,
    pub history: Vec<ShotRecord>,
}

impl Report {
    /// Builds the report of a finished solver (call [`Solver::finish`] first).
    pub fn new<H: Hemicube>(device: &str, texture_levels: u8, solver: &Solver<'_, H>) -> Report {
        let h = &solver.hierarchy;
        let shots = solver.history.len();
        let t = solver.times;
        let n = shots.max(1) as f64;
        let per_shot = StageTimes {
            total: t.total / n,
            raster: t.raster / n,
            readback: t.readback / n,
            wait: t.wait / n,
            decode: t.decode / n,
            update: t.update / n,
            push_pull: t.push_pull / n,
            select: t.select / n,
        };
        let stats = h.stats();
        Report {
            device: device.to_string(),
            scene: SceneStats {
                name: solver.scene.name.clone(),
                polygons: h.polygon_count(),
                source_polygons: solver.scene.source_polygons,
                split_polygons: solver.scene.split_polygons,
                nodes: h.node_count(),
                leaves: h.leaf_count(),
                texture_levels,
            },
            settings: solver.settings.clone(),
            shots,
            unshot_fraction: solver.unshot_fraction(),
            stop: StopInfo {
                reason: solver.stop_reason(),
                error_estimate: solver.error_estimate(),
                return_fraction: solver.return_fraction(),
                max_closure_error: solver.history.iter().map(closure_error).fold(0.0, f64::max),
            },
            relax_omega: matches!(
                solver.settings.accel,
                Acceleration::Auto | Acceleration::Relax
            )
            .then(|| solver.relaxation()),
            power: Power {
                emitted: h.emitted_power(),
                total: h.total_power_exact(),
                unshot: h.unshot_power(),
            },
            timing_s: t,
            per_shot_s: per_shot,
            push_pulls: stats.push_pulls,
            push_pulls_skipped: stats.push_pulls_skipped,
            recentred_shots: solver.recentred_shots(),
            links_by_level: solver.history.iter().fold([0; LINK_LEVELS], |mut sum, r| {
                for (s, n) in sum.iter_mut().zip(r.decode.links_by_level) {
                    *s += n;
                }
                sum
            }),
            objects: h
                .object_means(solver.scene)
                .into_iter()
                .map(|(name, area, mean_radiosity)| ObjectResult {
                    name,
                    area,
                    mean_radiosity,
                })
                .collect(),
            left_out: left_out(solver),
            warnings: solver
                .scene
                .warnings
                .iter()
                .cloned()
                .chain(no_light_reached(solver))
                .chain(unconverged(solver))
                .collect(),
            history: solver.history.clone(),
        }
    }

    /// The solve's own warnings, not the scene's (printed after the solve).
    pub fn solve_warnings(&self) -> impl Iterator<Item = &Warning> {
        self.warnings.iter().filter(|w| {
            matches!(
                w.kind,
                WarningKind::NoLightReached | WarningKind::Unconverged
            )
        })
    }

    /// The left-out entry of `kind`, if leave-out was on.
    pub fn left_out(&self, kind: LeftOutKind) -> Option<&LeftOut> {
        self.left_out.iter().find(|l| l.kind == kind)
    }

    /// Writes the report as JSON atomically: a temporary file beside `path`, then a rename.
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| Error::Output {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        crate::output::write_atomic(path, &json)
    }

    /// The timing table in the paper's terms.
    pub fn timing_table(&self) -> String {
        let t = &self.timing_s;
        let p = &self.per_shot_s;
        let ms = |s: f64| s * 1e3;
        let ff = t.raster + t.readback;
        let hier = t.decode + t.update + t.push_pull + t.select;
        let mut s = String::new();
        s += &format!(
            "{} shots on {} ({} polygons, {} of {} cut; {} leaves), {} in {:.3} s\n",
            self.shots,
            self.device,
            self.scene.polygons,
            self.scene.split_polygons,
            self.scene.source_polygons,
            self.scene.leaves,
            self.settings.variant.name(),
            t.total
        );
        s += "stage              total s   per shot ms   share\n";
        let row = |name: &str, total: f64, per: f64| {
            format!(
                "{name:<18} {total:>8.3}   {:>11.3}   {:>4.0} %\n",
                ms(per),
                100.0 * total / t.total.max(1e-12)
            )
        };
        s += &row("raster (GPU)", t.raster, p.raster);
        s += &row("readback (GPU)", t.readback, p.readback);
        s += &row("fence wait (CPU)", t.wait, p.wait);
        s += &row("decode", t.decode, p.decode);
        s += &row("update dI", t.update, p.update);
        s += &row("push-pull", t.push_pull, p.push_pull);
        s += &row("select", t.select, p.select);
        s += &format!(
            "form factors (raster + readback) {:.3} s, hierarchy (decode + update + push-pull + select) {:.3} s; readback is {:.0} % of form factors\n",
            ff,
            hier,
            100.0 * t.readback / ff.max(1e-12)
        );
        s
    }
}

/// The report's `left_out` list: what the run skipped and what that saved.
fn left_out<H: Hemicube>(solver: &Solver<'_, H>) -> Vec<LeftOut> {
    let s = &solver.settings.hierarchy;
    if !s.leave_out {
        return Vec::new();
    }
    let c = solver.left_out;
    let item = |kind, what: &str, count: u64, saved: Option<f64>, unit: Option<&str>| LeftOut {
        kind,
        what: what.to_string(),
        count,
        saved,
        unit: unit.map(str::to_string),
    };
    // Bytes per hierarchy node: B, dB, dI (3 x RGB f64) and the area (f64).
    const NODE_BYTES: f64 = 80.0;
    let full = crate::radiosity::hierarchy::HierarchySettings {
        leave_out: false,
        ..s.clone()
    };
    let mut inert = 0u64;
    let mut nodes_saved = 0usize;
    for p in &solver.scene.polygons {
        if !p.is_emitter() && !p.is_reflector() {
            inert += 1;
            nodes_saved += crate::radiosity::node::tree_size(full.depth_for(p)) - 1;
        }
    }
    vec![
        item(
            LeftOutKind::CulledDraws,
            "polygon draws culled before the draw (behind the shooter's plane)",
            c.polygons_culled,
            Some(c.vertices_culled as f64),
            Some("vertices not drawn"),
        ),
        item(
            LeftOutKind::EmptyFaces,
            "hemicube faces that saw no geometry, not drawn",
            c.faces_skipped,
            None,
            None,
        ),
        item(
            LeftOutKind::OcclusionPasses,
            "partial-occlusion passes skipped (shot provably sees no occluder)",
            c.occlusion_passes_skipped,
            None,
            None,
        ),
        item(
            LeftOutKind::BlackUpdates,
            "updates to receivers of reflectance 0",
            c.updates_skipped,
            None,
            None,
        ),
        item(
            LeftOutKind::InertHierarchy,
            "hierarchy below the root of polygons that neither reflect nor emit",
            inert,
            Some(nodes_saved as f64 * NODE_BYTES),
            Some("bytes"),
        ),
        item(
            LeftOutKind::CullCost,
            "cost of the culling decisions",
            solver.history.len() as u64,
            Some(-c.cull_s),
            Some("s"),
        ),
    ]
}
