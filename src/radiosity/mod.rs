//! The radiosity core. No Vulkan type appears here: the solver drives any [`Hemicube`]
//! implementation and decodes its read-back pixels itself, so the decode is tested without a GPU
//! and shared by every backend.

pub mod formfactor;
pub mod hemicube;
pub mod hierarchy;
pub mod node;

pub use hemicube::{Hemicube, Readback, RenderTiming, Shot};
pub mod cull;
pub mod decode;
pub mod fake;
pub mod report;
pub mod solver;
