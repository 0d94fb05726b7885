//! miprad: progressive hierarchical radiosity after "Calculating Hierarchical Radiosity Form
//! Factors Using Programmable Graphics Hardware": mipmapped ID textures link shooters to
//! receivers, a fragment shader computes analytic differential-area-to-polygon form factors,
//! and partial occlusion falls back to pixel counting with a clamp.
//!
//! Module map:
//! - [`scene`]: polygons, materials and cameras loaded from OBJ/MTL; validation.
//! - [`radiosity`]: the core (hierarchies, form-factor math, decode, solver, report). It knows
//!   no Vulkan type; it talks to the GPU through the [`radiosity::Hemicube`] trait.
//! - [`vk`]: everything `ash`: context, memory, the ID texture, the hemicube pass, timers.
//! - [`mod@reference`]: an independent CPU solver in `f64` used to measure error.
//! - [`difference`]: the reference, and a solution's error against it, as images.
//! - [`solution`]: saved solves (`.mrad` files) to resume, render, view and export.
//! - [`export`]: the solved mesh as glTF 2.0 binary with per-vertex radiance.
//! - [`trace`], [`timeline`]: a solve's timeline as trace-event JSON, and its SVG picture.

pub mod atlas;
pub mod bench;
pub mod difference;
pub mod error;
pub mod export;
pub mod output;
pub mod radiosity;
pub mod reference;
pub mod render;
pub mod scene;
pub mod session;
pub mod solution;
pub mod timeline;
pub mod trace;
pub mod vk;

pub use error::{Error, Result, Setting};
