//! Solution files (`.mrad`): the state of a solve, saved so that later commands render, view
//! or export it without solving again, and so that a solve can be resumed and continue exactly
//! as if it had not stopped. The byte layout is documented in `docs/solution-format.md`; this
//! module is its only reader and writer, and knows no Vulkan type.
//!
//! What is saved is the solver's state *before* the final push-pull: per node `B`, `dB` and the
//! pending `dI`, per polygon its unshot power, dirty flag and unpushed levels, and the solver's
//! reference power, relaxation sums and shot history. A resumed solve therefore takes the same
//! shots as an uninterrupted one; a renderer push-pulls after loading.
//!
//! A solution belongs to one scene as cut by its settings: a fingerprint per polygon (geometry
//! and material separately) is stored, and [`Solution::check_scene`] names the first polygon
//! that differs. Reading never panics and never allocates more than the file's length
//! implies: every count in the header is checked against limits and against the file's size
//! before anything is allocated, and a checksum covers every byte.

use crate::error::{Error, Result};
use crate::radiosity::decode::{DecodeStats, Variant};
use crate::radiosity::formfactor::AcosMode;
use crate::radiosity::hemicube::{Hemicube, Shot};
use crate::radiosity::hierarchy::{
    Hierarchy, HierarchySettings, HierarchyStats, Shooter, MAX_NODES,
};
use crate::radiosity::node::{tree_size, NodeId, MAX_LEVEL, MAX_POLYGONS};
use crate::radiosity::solver::{
    Acceleration, ChosenShot, LeftOutCounts, ShotRecord, SolveSettings, Solver, StageTimes,
    WholeCut,
};
use crate::scene::{Polygon, Rgb, Scene};
use glam::DVec3;
use std::path::{Path, PathBuf};

/// The file's first eight bytes (PNG-style: a non-ASCII byte, the name, CR LF, ^Z, so text-mode
/// transfers and truncated downloads are caught).
pub const MAGIC: [u8; 8] = *b"\x89MRAD\r\n\x1a";

/// The format version this build reads and writes. Bumped whenever the layout changes, or the
/// meaning of the saved state does (a solver or hierarchy change that would make a resumed
/// solve differ from an uninterrupted one).
pub const VERSION: u32 = 8;

/// The oldest version this build reads: version 7 is version 8 without chosen shots (its
/// reserved header field, now their count, is 0).
pub const OLDEST_READ: u32 = 7;

/// Most chosen shots a file may record (a batch drawn ahead: [`SolveSettings::MAX_BATCH`]).
pub const MAX_CHOSEN: u64 = SolveSettings::MAX_BATCH as u64;

/// Most shots a file may record.
pub const MAX_SHOTS: u64 = 1 << 32;

/// Bytes of the fixed header: magic, version, chosen shots, two fingerprints, four counts.
pub const HEADER_BYTES: usize = 8 + 4 + 4 + 8 + 8 + 4 * 8;
/// Bytes of the settings block.
pub const SETTINGS_BYTES: usize = 50 + 14 + 9 + 9 + 1 + 9 + 1 + 1 + 1 + 1 + 1 + 4 + 1 + 1 + 4 + 1;
/// Bytes of the solver-state block.
pub const STATE_BYTES: usize = 1 + 8 + 9 + 6 * 8 + 3 * 8 + 3 * 8 + 8 + 8 * 8 + 5 * 8 + 8;
/// Bytes per polygon record.
pub const POLYGON_BYTES: usize = 8 + 8 + 1 + 1 + 2 + 3 * 8;
/// Bytes per node record (`B` and `dB`).
pub const NODE_BYTES: usize = 6 * 8;
/// Bytes per pending record (`dI` of one node of a dirty polygon).
pub const PENDING_BYTES: usize = 3 * 8;
/// Bytes per shot record.
pub const SHOT_BYTES: usize = 4 + 1 + 4 + 4 + 8 + 3 * 8 + 8 + 8 + 6 * 8 + 8 + 3 * 3 * 8 + 8;
/// Bytes per chosen-shot record ([`ChosenShot`]).
pub const CHOSEN_BYTES: usize =
    (4 + 1 + 4 + 4 + 3 * 8 + 3 * 8 + 8 + 1) + (1 + 4 + 3 * 8 + 8) + (7 * 3 * 8 + 4 + 8) + 3 * 8 + 2;
/// Bytes of the trailing checksum.
pub const CHECKSUM_BYTES: usize = 8;

/// Why a solution file cannot be used. Each names what differs.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolutionError {
    /// The first eight bytes are not [`MAGIC`].
    #[error(
        "not a miprad solution file: it starts with {found:02x?}, a solution with {MAGIC:02x?}"
    )]
    Magic { found: Vec<u8> },
    /// Another format version.
    #[error("format version {found}; this build reads versions {OLDEST_READ} to {VERSION}")]
    Version { found: u32 },
    /// The file ends inside `section`.
    #[error("truncated in the {section}: {len} bytes, where its header's counts need {needed}")]
    Truncated {
        section: &'static str,
        len: u64,
        needed: u64,
    },
    /// A count in the header beyond what any solution can hold.
    #[error("the header's {what} {count} exceeds the limit {limit}")]
    Count {
        what: &'static str,
        count: u64,
        limit: u64,
    },
    /// Bytes after the checksum.
    #[error("{} bytes more than the {needed} its header's counts give", .len - .needed)]
    Trailing { len: u64, needed: u64 },
    /// The checksum does not match the bytes.
    #[error("corrupt: checksum {stored:016x} stored, {computed:016x} computed from the bytes")]
    Checksum { stored: u64, computed: u64 },
    /// A value no writer produces (the checksum matched, so the writer was not this one).
    #[error("invalid {what}")]
    Invalid { what: String },
    /// The file is sound but belongs to another scene (or other settings).
    #[error("made for another scene: {what}")]
    Scene { what: String },
}

impl SolutionError {
    /// This error as the library's, naming the file.
    pub fn at(self, path: &Path) -> Error {
        Error::Solution {
            path: path.to_path_buf(),
            problem: self,
        }
    }

    fn invalid(what: impl Into<String>) -> SolutionError {
        SolutionError::Invalid { what: what.into() }
    }
}

/// Why the saved solve stopped (`None`: it could have gone on).
pub use crate::radiosity::solver::StopReason;

const STOP_CODES: [Option<StopReason>; 6] = [
    None,
    Some(StopReason::Converged),
    Some(StopReason::Until),
    Some(StopReason::Shots),
    Some(StopReason::ShotCap),
    Some(StopReason::NothingToShoot),
];

fn stop_code(s: Option<StopReason>) -> u8 {
    STOP_CODES.iter().position(|&c| c == s).unwrap_or(0) as u8
}

/// A stop reason in words, for messages.
pub fn describe_stop(s: Option<StopReason>) -> &'static str {
    match s {
        None => "unfinished",
        Some(StopReason::Converged) => "converged (estimated error within the tolerance)",
        Some(StopReason::Until) => "unshot power at its target",
        Some(StopReason::Shots) => "the requested shots taken",
        Some(StopReason::ShotCap) => "the safety cap on shots reached, not converged",
        Some(StopReason::NothingToShoot) => "nothing left to shoot",
    }
}

fn accel_code(a: Acceleration) -> u8 {
    match a {
        Acceleration::Auto => 0,
        Acceleration::Plain => 1,
        Acceleration::Overshoot => 2,
        Acceleration::Relax => 3,
    }
}

/// The hierarchies' state ([`Hierarchy::export_state`]). `di` has an entry per node; only
/// dirty polygons' entries can be non-zero, and only those are written.
#[derive(Clone, Debug, PartialEq)]
pub struct HierarchyState {
    pub depth: Vec<u8>,
    pub b: Vec<Rgb>,
    pub db: Vec<Rgb>,
    pub di: Vec<Rgb>,
    pub unshot_power: Vec<Rgb>,
    pub dirty: Vec<bool>,
    pub unpushed_levels: Vec<u16>,
    pub reflected: Rgb,
    pub stats: HierarchyStats,
    pub push_pull_s: f64,
}

/// The solver's state ([`Solver::export_state`]).
#[derive(Clone, Debug)]
pub struct SolverState {
    pub reference_power: Option<f64>,
    pub sent_returned: [Rgb; 2],
    pub times: StageTimes,
    pub left_out: LeftOutCounts,
    pub history: Vec<ShotRecord>,
    /// The shots chosen and not taken when it stopped, to be taken first on resuming.
    pub chosen: Vec<ChosenShot>,
}

/// One polygon's fingerprint: its geometry (corner count, corners, stitches) and its material
/// (reflectance, emission, object index), each an FNV-1a hash of the values' bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolygonPrint {
    pub geometry: u64,
    pub material: u64,
}

/// A saved solve.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The settings it was solved with (a resume keeps all but the stop).
    pub settings: SolveSettings,
    /// Per polygon of the cut scene.
    pub polygons: Vec<PolygonPrint>,
    pub hierarchy: HierarchyState,
    pub solver: SolverState,
    pub stop: Option<StopReason>,
    pub unshot_fraction: f64,
}

/// FNV-1a, 64 bits.
#[derive(Clone, Copy)]
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(mut self, b: &[u8]) -> Fnv {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }
    fn f64(self, v: f64) -> Fnv {
        self.bytes(&v.to_bits().to_le_bytes())
    }
    fn u64(self, v: u64) -> Fnv {
        self.bytes(&v.to_le_bytes())
    }
}

/// FNV-1a 64 of `bytes` (the file's checksum).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    Fnv::new().bytes(bytes).0
}

/// The fingerprint of one polygon as cut.
pub fn polygon_print(p: &Polygon) -> PolygonPrint {
    let mut g = Fnv::new().bytes(&[p.sides]);
    for c in &p.corners {
        g = g.f64(c.x).f64(c.y).f64(c.z);
    }
    g = g.u64(p.stitches.len() as u64);
    for s in &p.stitches {
        g = g.f64(s.x).f64(s.y).f64(s.z);
    }
    let mut m = Fnv::new();
    for v in p.reflectance.iter().chain(&p.emission) {
        m = m.f64(*v);
    }
    m = m.u64(p.object as u64);
    PolygonPrint {
        geometry: g.0,
        material: m.0,
    }
}

/// The fingerprints of every polygon of `scene` (cut as it will be solved).
pub fn polygon_prints(scene: &Scene) -> Vec<PolygonPrint> {
    scene.polygons.iter().map(polygon_print).collect()
}

/// The scene's fingerprint: one hash of the polygon count and every polygon's prints.
pub fn scene_fingerprint(prints: &[PolygonPrint]) -> u64 {
    let mut h = Fnv::new().u64(prints.len() as u64);
    for p in prints {
        h = h.u64(p.geometry).u64(p.material);
    }
    h.0
}

/// The fingerprint of the settings that shape the hierarchies and the cut: patch size,
/// deepest level, leave-out and the cut's aspect.
pub fn settings_fingerprint(h: &HierarchySettings) -> u64 {
    Fnv::new()
        .f64(h.patch_size)
        .bytes(&[h.max_level, u8::from(h.leave_out)])
        .f64(h.max_aspect)
        .0
}

/// Little-endian writer.
struct Out(Vec<u8>);

impl Out {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    fn rgb(&mut self, v: Rgb) {
        v.iter().for_each(|&x| self.f64(x));
    }
    fn flag(&mut self, v: bool) {
        self.u8(u8::from(v));
    }
}

/// Little-endian reader over a buffer whose length was checked against the header's counts.
/// A short read is still an error (never a panic).
struct In<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl In<'_> {
    fn take<const N: usize>(&mut self) -> std::result::Result<[u8; N], SolutionError> {
        let end = self.pos + N;
        let b = self.bytes.get(self.pos..end).ok_or_else(|| {
            SolutionError::invalid(format!("read past the end at byte {}", self.pos))
        })?;
        self.pos = end;
        let mut out = [0; N];
        out.copy_from_slice(b);
        Ok(out)
    }
    fn u8(&mut self) -> std::result::Result<u8, SolutionError> {
        Ok(self.take::<1>()?[0])
    }
    fn u16(&mut self) -> std::result::Result<u16, SolutionError> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> std::result::Result<u32, SolutionError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> std::result::Result<u64, SolutionError> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> std::result::Result<f32, SolutionError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn f64(&mut self) -> std::result::Result<f64, SolutionError> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn rgb(&mut self) -> std::result::Result<Rgb, SolutionError> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
    fn flag(&mut self, what: &str) -> std::result::Result<bool, SolutionError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(SolutionError::invalid(format!("{what} flag {v} (0 or 1)"))),
        }
    }
    fn usize(&mut self, what: &str) -> std::result::Result<usize, SolutionError> {
        let v = self.u64()?;
        usize::try_from(v).map_err(|_| SolutionError::invalid(format!("{what} {v}")))
    }
}

fn variant_code(v: Variant) -> u8 {
    match v {
        Variant::Hemicube => 0,
        Variant::Analytic => 1,
        Variant::Hybrid => 2,
        Variant::HybridClamp => 3,
    }
}

fn acos_code(a: AcosMode) -> u8 {
    match a {
        AcosMode::Exact => 0,
        AcosMode::Table => 1,
    }
}

fn write_settings(o: &mut Out, s: &SolveSettings) {
    let h = &s.hierarchy;
    o.f64(h.patch_size);
    o.u8(h.max_level);
    o.f64(h.shooter_size);
    o.f64(h.min_power_fraction);
    o.f64(h.strong_fraction);
    o.f64(h.near_fraction);
    o.flag(h.leave_out);
    o.f64(h.max_aspect);
    o.u8(variant_code(s.variant));
    o.u32(s.max_res);
    o.u32(s.min_res);
    o.f32(s.lod_bias);
    o.u8(acos_code(s.acos));
    o.flag(s.shots.is_some());
    o.u64(s.shots.unwrap_or(0) as u64);
    o.flag(s.until.is_some());
    o.f64(s.until.unwrap_or(0.0));
    o.flag(s.floor_shader);
    o.flag(s.tolerance.is_some());
    o.f64(s.tolerance.unwrap_or(0.0));
    o.flag(s.depth_prepass);
    o.u8(accel_code(s.accel));
    o.flag(s.closure);
    o.flag(s.power_centroid);
    o.u8(s.refine_links);
    o.f32(s.near_receiver);
    o.flag(s.whole_cuts);
    o.u8(s.refine_strong);
    o.u32(s.batch as u32);
    o.flag(s.draw_ahead);
}

fn read_settings(r: &mut In) -> std::result::Result<SolveSettings, SolutionError> {
    let hierarchy = HierarchySettings {
        patch_size: r.f64()?,
        max_level: r.u8()?,
        shooter_size: r.f64()?,
        min_power_fraction: r.f64()?,
        strong_fraction: r.f64()?,
        near_fraction: r.f64()?,
        leave_out: r.flag("leave-out")?,
        max_aspect: r.f64()?,
    };
    let variant = match r.u8()? {
        0 => Variant::Hemicube,
        1 => Variant::Analytic,
        2 => Variant::Hybrid,
        3 => Variant::HybridClamp,
        v => {
            return Err(SolutionError::invalid(format!(
                "form-factor variant code {v}"
            )))
        }
    };
    let (max_res, min_res, lod_bias) = (r.u32()?, r.u32()?, r.f32()?);
    let acos = match r.u8()? {
        0 => AcosMode::Exact,
        1 => AcosMode::Table,
        v => return Err(SolutionError::invalid(format!("edge-angle mode code {v}"))),
    };
    let has_shots = r.flag("shot limit")?;
    let shots = r.usize("shot limit")?;
    let has_until = r.flag("unshot target")?;
    let until = r.f64()?;
    let s = SolveSettings {
        hierarchy,
        variant,
        max_res,
        min_res,
        lod_bias,
        acos,
        shots: has_shots.then_some(shots),
        until: has_until.then_some(until),
        floor_shader: r.flag("floor shader")?,
        tolerance: {
            let has = r.flag("error tolerance")?;
            let t = r.f64()?;
            has.then_some(t)
        },
        depth_prepass: r.flag("depth pre-pass")?,
        accel: {
            let c = r.u8()?;
            [
                Acceleration::Auto,
                Acceleration::Plain,
                Acceleration::Overshoot,
                Acceleration::Relax,
            ]
            .into_iter()
            .find(|&a| accel_code(a) == c)
            .ok_or_else(|| SolutionError::invalid(format!("acceleration code {c}")))?
        },
        closure: r.flag("closure")?,
        power_centroid: r.flag("power centroid")?,
        refine_links: r.u8()?,
        near_receiver: r.f32()?,
        whole_cuts: r.flag("whole cuts")?,
        refine_strong: r.u8()?,
        batch: r.u32()? as usize,
        draw_ahead: r.flag("draw ahead")?,
    };
    s.validate()
        .map_err(|e| SolutionError::invalid(format!("settings: {e}")))?;
    Ok(s)
}

/// The sections of a file with the header's counts, in order, with their sizes.
fn sections(
    polygons: u64,
    nodes: u64,
    pending: u64,
    shots: u64,
    chosen: u64,
) -> [(&'static str, u64); 11] {
    [
        ("magic", 8),
        ("version", 4),
        ("header", (HEADER_BYTES - 12) as u64),
        ("settings", SETTINGS_BYTES as u64),
        ("solver state", STATE_BYTES as u64),
        ("polygon table", polygons * POLYGON_BYTES as u64),
        ("node radiosity", nodes * NODE_BYTES as u64),
        ("pending radiosity", pending * PENDING_BYTES as u64),
        ("shot history", shots * SHOT_BYTES as u64),
        ("chosen shots", chosen * CHOSEN_BYTES as u64),
        ("checksum", CHECKSUM_BYTES as u64),
    ]
}

/// `Truncated` naming the section in which a file of `len` bytes ends, or `Ok` when it holds
/// all of them.
fn check_length(
    len: u64,
    sections: &[(&'static str, u64)],
) -> std::result::Result<(), SolutionError> {
    let needed: u64 = sections.iter().map(|s| s.1).sum();
    let mut end = 0u64;
    for &(section, size) in sections {
        end += size;
        if len < end {
            return Err(SolutionError::Truncated {
                section,
                len,
                needed,
            });
        }
    }
    if len > needed {
        return Err(SolutionError::Trailing { len, needed });
    }
    Ok(())
}

impl Solution {
    /// The state of `solver` as it stands (call before [`Solver::finish`], whose push-pull a
    /// resumed solve would not have made).
    pub fn capture<H: Hemicube>(solver: &Solver<'_, H>) -> Solution {
        Solution {
            settings: solver.settings.clone(),
            polygons: polygon_prints(solver.scene),
            hierarchy: solver.hierarchy.export_state(),
            solver: solver.export_state(),
            stop: solver.stop_reason(),
            unshot_fraction: solver.unshot_fraction(),
        }
    }

    /// Shots taken.
    pub fn shots(&self) -> usize {
        self.solver.history.len()
    }

    /// The scene fingerprint stored in the header.
    pub fn scene_fingerprint(&self) -> u64 {
        scene_fingerprint(&self.polygons)
    }

    /// The file's bytes (docs/solution-format.md).
    pub fn to_bytes(&self) -> Vec<u8> {
        let h = &self.hierarchy;
        let pending: usize = (0..h.depth.len())
            .filter(|&p| h.dirty[p])
            .map(|p| tree_size(h.depth[p]))
            .sum();
        let shots = self.solver.history.len();
        let chosen = &self.solver.chosen;
        let size: u64 = sections(
            self.polygons.len() as u64,
            h.b.len() as u64,
            pending as u64,
            shots as u64,
            chosen.len() as u64,
        )
        .iter()
        .map(|s| s.1)
        .sum();
        let mut o = Out(Vec::with_capacity(size as usize));
        o.0.extend_from_slice(&MAGIC);
        o.u32(VERSION);
        o.u32(chosen.len() as u32);
        o.u64(self.scene_fingerprint());
        o.u64(settings_fingerprint(&self.settings.hierarchy));
        o.u64(self.polygons.len() as u64);
        o.u64(h.b.len() as u64);
        o.u64(pending as u64);
        o.u64(shots as u64);
        write_settings(&mut o, &self.settings);

        let s = &self.solver;
        o.u8(stop_code(self.stop));
        o.f64(self.unshot_fraction);
        o.flag(s.reference_power.is_some());
        o.f64(s.reference_power.unwrap_or(0.0));
        o.rgb(s.sent_returned[0]);
        o.rgb(s.sent_returned[1]);
        o.rgb(h.reflected);
        o.u64(h.stats.push_pulls);
        o.u64(h.stats.push_pulls_skipped);
        o.u64(h.stats.push_pull_nodes);
        o.f64(h.push_pull_s);
        let t = &s.times;
        for v in [
            t.total,
            t.raster,
            t.readback,
            t.wait,
            t.decode,
            t.update,
            t.push_pull,
            t.select,
        ] {
            o.f64(v);
        }
        let l = &s.left_out;
        for v in [
            l.polygons_culled,
            l.vertices_culled,
            l.faces_skipped,
            l.occlusion_passes_skipped,
            l.updates_skipped,
        ] {
            o.u64(v);
        }
        o.f64(l.cull_s);

        for (p, print) in self.polygons.iter().enumerate() {
            o.u64(print.geometry);
            o.u64(print.material);
            o.u8(h.depth[p]);
            o.flag(h.dirty[p]);
            o.u16(h.unpushed_levels[p]);
            o.rgb(h.unshot_power[p]);
        }
        for (b, db) in h.b.iter().zip(&h.db) {
            o.rgb(*b);
            o.rgb(*db);
        }
        let mut start = 0;
        for p in 0..h.depth.len() {
            let n = tree_size(h.depth[p]);
            if h.dirty[p] {
                h.di[start..start + n].iter().for_each(|&d| o.rgb(d));
            }
            start += n;
        }
        for r in &s.history {
            o.u32(r.polygon as u32);
            o.u8(r.level);
            o.u32(r.pieces);
            o.u32(r.res);
            o.u64(r.links as u64);
            o.rgb(r.power);
            o.f64(r.unshot_fraction);
            o.f64(r.time_s);
            let d = &r.decode;
            for v in [
                d.pixels,
                d.nodes_seen,
                d.merged,
                d.fill_ins,
                d.partial,
                d.invalid,
            ] {
                o.u64(v as u64);
            }
            o.f64(d.covered);
            o.rgb(r.sent);
            o.rgb(r.received);
            o.rgb(r.escaped);
            o.f64(r.closure_scale);
        }
        for c in chosen {
            let s = &c.shooter;
            o.u32(s.polygon as u32);
            o.u8(s.node.level);
            o.u32(s.node.x);
            o.u32(s.node.y);
            o.rgb(s.unshot);
            o.rgb(s.power);
            o.f64(s.area);
            o.u8(s.near_levels);
            o.flag(c.whole.is_some());
            let w = c.whole.unwrap_or(WholeCut {
                run: 0,
                power: [0.0; 3],
                area: 0.0,
            });
            o.u32(w.run as u32);
            o.rgb(w.power);
            o.f64(w.area);
            let shot = &c.shot;
            for v in shot
                .corners
                .iter()
                .chain([&shot.centre, &shot.normal, &shot.tangent])
            {
                o.rgb(v.to_array());
            }
            o.u32(shot.res);
            o.f64(shot.area);
            o.rgb(c.node_centre.to_array());
            o.flag(c.strong);
            o.flag(c.heavy);
        }
        let sum = fnv1a(&o.0);
        o.u64(sum);
        debug_assert_eq!(o.0.len() as u64, size);
        o.0
    }

    /// Parses a file's bytes; see [`SolutionError`] for what is refused.
    pub fn from_bytes(bytes: &[u8]) -> std::result::Result<Solution, SolutionError> {
        let len = bytes.len() as u64;
        let short = |section: &'static str, needed: usize| SolutionError::Truncated {
            section,
            len,
            needed: needed as u64,
        };
        if bytes.len() < 8 {
            return Err(short("magic", HEADER_BYTES));
        }
        if bytes[..8] != MAGIC {
            return Err(SolutionError::Magic {
                found: bytes[..8].to_vec(),
            });
        }
        if bytes.len() < 12 {
            return Err(short("version", HEADER_BYTES));
        }
        let mut r = In { bytes, pos: 8 };
        let version = r.u32()?;
        if !(OLDEST_READ..=VERSION).contains(&version) {
            return Err(SolutionError::Version { found: version });
        }
        if bytes.len() < HEADER_BYTES {
            return Err(short("header", HEADER_BYTES));
        }
        let chosen = u64::from(r.u32()?);
        if version < 8 && chosen != 0 {
            return Err(SolutionError::invalid(format!(
                "{chosen} chosen shots in a version {version} file, which has none"
            )));
        }
        let (scene_fp, settings_fp) = (r.u64()?, r.u64()?);
        let (polygons, nodes, pending, shots) = (r.u64()?, r.u64()?, r.u64()?, r.u64()?);
        for (what, count, limit) in [
            ("polygon count", polygons, MAX_POLYGONS as u64),
            ("node count", nodes, MAX_NODES as u64),
            ("pending node count", pending, nodes),
            ("shot count", shots, MAX_SHOTS),
            ("chosen shot count", chosen, MAX_CHOSEN),
        ] {
            if count > limit {
                return Err(SolutionError::Count { what, count, limit });
            }
        }
        if polygons > nodes {
            return Err(SolutionError::Count {
                what: "polygon count",
                count: polygons,
                limit: nodes,
            });
        }
        // Below the limits these products fit a u64 by far; the file must hold all of it
        // before anything is allocated.
        check_length(len, &sections(polygons, nodes, pending, shots, chosen))?;
        let body = &bytes[..bytes.len() - CHECKSUM_BYTES];
        let stored = u64::from_le_bytes(
            bytes[bytes.len() - CHECKSUM_BYTES..]
                .try_into()
                .map_err(|_| SolutionError::invalid("checksum"))?,
        );
        let computed = fnv1a(body);
        if stored != computed {
            return Err(SolutionError::Checksum { stored, computed });
        }
        // Counts now bounded by the file's length, so they fit in memory as its bytes do.
        let (polygons, nodes, pending, shots, chosen) = (
            polygons as usize,
            nodes as usize,
            pending as usize,
            shots as usize,
            chosen as usize,
        );

        let settings = read_settings(&mut r)?;
        if settings_fingerprint(&settings.hierarchy) != settings_fp {
            return Err(SolutionError::invalid(
                "settings: their fingerprint in the header does not match the settings block",
            ));
        }
        let stop = *STOP_CODES
            .get(usize::from(r.u8()?))
            .ok_or_else(|| SolutionError::invalid("stop reason code"))?;
        let unshot_fraction = r.f64()?;
        let has_reference = r.flag("reference power")?;
        let reference = r.f64()?;
        let sent_returned = [r.rgb()?, r.rgb()?];
        let reflected = r.rgb()?;
        let stats = HierarchyStats {
            push_pulls: r.u64()?,
            push_pulls_skipped: r.u64()?,
            push_pull_nodes: r.u64()?,
        };
        let push_pull_s = r.f64()?;
        let times = StageTimes {
            total: r.f64()?,
            raster: r.f64()?,
            readback: r.f64()?,
            wait: r.f64()?,
            decode: r.f64()?,
            update: r.f64()?,
            push_pull: r.f64()?,
            select: r.f64()?,
        };
        let left_out = LeftOutCounts {
            polygons_culled: r.u64()?,
            vertices_culled: r.u64()?,
            faces_skipped: r.u64()?,
            occlusion_passes_skipped: r.u64()?,
            updates_skipped: r.u64()?,
            cull_s: r.f64()?,
        };

        let mut prints = Vec::with_capacity(polygons);
        let mut depth = Vec::with_capacity(polygons);
        let mut dirty = Vec::with_capacity(polygons);
        let mut unpushed_levels = Vec::with_capacity(polygons);
        let mut unshot_power = Vec::with_capacity(polygons);
        let (mut node_sum, mut pending_sum) = (0usize, 0usize);
        for p in 0..polygons {
            prints.push(PolygonPrint {
                geometry: r.u64()?,
                material: r.u64()?,
            });
            let d = r.u8()?;
            if d > MAX_LEVEL {
                return Err(SolutionError::invalid(format!(
                    "depth {d} of polygon {p} (at most {MAX_LEVEL})"
                )));
            }
            let is_dirty = r.flag("dirty")?;
            node_sum += tree_size(d);
            if is_dirty {
                pending_sum += tree_size(d);
            }
            depth.push(d);
            dirty.push(is_dirty);
            unpushed_levels.push(r.u16()?);
            unshot_power.push(r.rgb()?);
        }
        if node_sum != nodes || pending_sum != pending {
            return Err(SolutionError::invalid(format!(
                "polygon table: its depths give {node_sum} nodes and {pending_sum} pending, \
                 the header says {nodes} and {pending}"
            )));
        }
        if scene_fingerprint(&prints) != scene_fp {
            return Err(SolutionError::invalid(
                "polygon table: the scene fingerprint in the header does not match it",
            ));
        }
        let mut b = Vec::with_capacity(nodes);
        let mut db = Vec::with_capacity(nodes);
        for _ in 0..nodes {
            b.push(r.rgb()?);
            db.push(r.rgb()?);
        }
        let mut di = vec![[0.0; 3]; nodes];
        let mut start = 0;
        for p in 0..polygons {
            let n = tree_size(depth[p]);
            if dirty[p] {
                for d in &mut di[start..start + n] {
                    *d = r.rgb()?;
                }
            }
            start += n;
        }
        let mut history = Vec::with_capacity(shots);
        for index in 0..shots {
            let polygon = r.u32()? as usize;
            let level = r.u8()?;
            if polygon >= polygons || level > depth[polygon] {
                return Err(SolutionError::invalid(format!(
                    "shot {index}: polygon {polygon} level {level}"
                )));
            }
            let pieces = r.u32()?;
            if pieces == 0 || pieces as usize > polygons {
                return Err(SolutionError::invalid(format!(
                    "shot {index}: {pieces} pieces from polygon {polygon}"
                )));
            }
            let res = r.u32()?;
            let links = r.usize("link count")?;
            let power = r.rgb()?;
            let (unshot_fraction, time_s) = (r.f64()?, r.f64()?);
            let decode = DecodeStats {
                pixels: r.usize("pixel count")?,
                nodes_seen: r.usize("node count")?,
                merged: r.usize("merge count")?,
                fill_ins: r.usize("fill-in count")?,
                partial: r.usize("partial count")?,
                invalid: r.usize("invalid count")?,
                covered: 0.0,
                // Not saved: the restored shots' levels are unknown.
                links_by_level: [0; crate::radiosity::decode::LINK_LEVELS],
                refined: 0,
            };
            let decode = DecodeStats {
                covered: r.f64()?,
                ..decode
            };
            let (sent, received, escaped) = (r.rgb()?, r.rgb()?, r.rgb()?);
            let closure_scale = r.f64()?;
            history.push(ShotRecord {
                index,
                polygon,
                level,
                pieces,
                res,
                links,
                power,
                unshot_fraction,
                time_s,
                decode,
                sent,
                received,
                escaped,
                closure_scale,
            });
        }
        let mut chosen_shots = Vec::with_capacity(chosen);
        for k in 0..chosen {
            let polygon = r.u32()? as usize;
            let (level, x, y) = (r.u8()?, r.u32()?, r.u32()?);
            let side = 1u64 << level.min(63);
            if polygon >= polygons
                || level > depth[polygon]
                || u64::from(x) >= side
                || u64::from(y) >= side
            {
                return Err(SolutionError::invalid(format!(
                    "chosen shot {k}: polygon {polygon}, node ({x}, {y}) at level {level}"
                )));
            }
            let node = NodeId { level, x, y };
            let shooter = Shooter {
                polygon,
                node,
                unshot: r.rgb()?,
                power: r.rgb()?,
                area: r.f64()?,
                near_levels: r.u8()?,
            };
            let is_whole = r.flag("whole run")?;
            let (run, power, area) = (r.u32()? as usize, r.rgb()?, r.f64()?);
            let mut v = [DVec3::ZERO; 7];
            for p in &mut v {
                *p = DVec3::from_array(r.rgb()?);
            }
            let shot = Shot {
                polygon,
                node,
                corners: [v[0], v[1], v[2], v[3]],
                centre: v[4],
                normal: v[5],
                tangent: v[6],
                res: r.u32()?,
                area: r.f64()?,
            };
            let node_centre = DVec3::from_array(r.rgb()?);
            let (strong, heavy) = (r.flag("strong")?, r.flag("heavy")?);
            chosen_shots.push(ChosenShot {
                shooter,
                whole: is_whole.then_some(WholeCut { run, power, area }),
                shot,
                node_centre,
                strong,
                heavy,
            });
        }
        debug_assert_eq!(r.pos, body.len());
        Ok(Solution {
            settings,
            polygons: prints,
            hierarchy: HierarchyState {
                depth,
                b,
                db,
                di,
                unshot_power,
                dirty,
                unpushed_levels,
                reflected,
                stats,
                push_pull_s,
            },
            solver: SolverState {
                reference_power: has_reference.then_some(reference),
                sent_returned,
                times,
                left_out,
                history,
                chosen: chosen_shots,
            },
            stop,
            unshot_fraction,
        })
    }

    /// Writes the file atomically ([`crate::output::write_atomic`]).
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::output::write_atomic(path, &self.to_bytes())
    }

    /// Reads a file: [`Error::Io`] when it cannot be read, [`Error::Solution`] naming the path
    /// and what is wrong when it is no usable solution.
    pub fn read(path: &Path) -> Result<Solution> {
        let bytes = std::fs::read(path).map_err(|e| Error::Io {
            path: PathBuf::from(path),
            source: e,
        })?;
        Solution::from_bytes(&bytes).map_err(|e| e.at(path))
    }

    /// Checks that `scene` (cut by [`crate::session::mesh`] with this solution's settings) is
    /// the scene this solution was solved for: the same polygon count, and every polygon's
    /// geometry and material fingerprints. Names the first polygon that differs.
    pub fn check_scene(&self, scene: &Scene) -> std::result::Result<(), SolutionError> {
        let here = polygon_prints(scene);
        if here.len() != self.polygons.len() {
            return Err(SolutionError::Scene {
                what: format!(
                    "the scene has {} polygons as cut, the solution {}",
                    here.len(),
                    self.polygons.len()
                ),
            });
        }
        for (p, (a, b)) in here.iter().zip(&self.polygons).enumerate() {
            let part = if a.geometry != b.geometry {
                "geometry"
            } else if a.material != b.material {
                "material"
            } else {
                continue;
            };
            let object = scene
                .polygons
                .get(p)
                .and_then(|q| scene.objects.get(q.object))
                .map(|o| format!(" (object {o})"))
                .unwrap_or_default();
            return Err(SolutionError::Scene {
                what: format!("polygon {p}{object}: its {part} differs"),
            });
        }
        Ok(())
    }

    /// Builds the hierarchies of `scene` (checked by [`Solution::check_scene`]) holding this
    /// solution's state, not yet pushed: call [`Hierarchy::push_pull_all`] before output.
    pub fn restore_hierarchy(
        &self,
        scene: &Scene,
    ) -> std::result::Result<Hierarchy, SolutionError> {
        self.check_scene(scene)?;
        let mut h = Hierarchy::new(scene, &self.settings.hierarchy)
            .map_err(|e| SolutionError::invalid(format!("hierarchy: {e}")))?;
        h.restore_state(self.hierarchy.clone())
            .map_err(|e| SolutionError::Scene {
                what: format!("{e} (a build with another depth rule?)"),
            })?;
        Ok(h)
    }

    /// Restores this solution into `solver`, fresh from [`Solver::new`] over `scene` cut with
    /// this solution's hierarchy settings: after it, the solver continues the saved solve.
    pub fn restore_into<H: Hemicube>(
        &self,
        solver: &mut Solver<'_, H>,
    ) -> std::result::Result<(), SolutionError> {
        self.check_scene(solver.scene)?;
        if !solver.history.is_empty() {
            return Err(SolutionError::invalid(format!(
                "a solution restored into a solver that has already shot {} times",
                solver.history.len()
            )));
        }
        let mismatch = |e: Error| SolutionError::Scene {
            what: format!("{e} (a build with another depth rule?)"),
        };
        if settings_fingerprint(&solver.settings.hierarchy)
            != settings_fingerprint(&self.settings.hierarchy)
        {
            return Err(SolutionError::Scene {
                what: "the hierarchy settings differ from the solution's".into(),
            });
        }
        solver
            .hierarchy
            .restore_state(self.hierarchy.clone())
            .map_err(mismatch)?;
        solver
            .restore_state(self.solver.clone())
            .map_err(|e| SolutionError::invalid(e.to_string()))
    }
}

#[cfg(test)]
#[path = "solution_tests.rs"]
mod tests;
