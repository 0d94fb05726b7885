//! The radiosity core: hierarchies, form factors, the hemicube's layout, the decode of its
//! read-back pixels into links, and the progressive solver. No Vulkan type appears here: the
//! solver drives any [`Hemicube`] implementation ([`crate::vk::hemicube::VkHemicube`] is the
//! GPU one) and decodes its pixels itself, so every backend shares one decode.
//!
//! The decode and the solver are unit-tested without a device: [`fake::FakeHemicube`] answers
//! each shot with a hand-painted pixel grid, and `decode_tests.rs` and `solver_tests.rs` compare
//! the links, updates, residuals and stops against values worked out by hand or from the `f64`
//! functions of [`formfactor`]. The tests under `tests/` solve through the Vulkan backend
//! (lavapipe where there is no GPU), which also checks what only a rasteriser shows: the IDs,
//! mip levels and analytic values the shaders write.

pub mod formfactor;
pub mod hemicube;
pub mod hierarchy;
pub mod near;
pub mod node;

pub use hemicube::{Hemicube, Readback, RenderTiming, Shot};
pub mod cull;
pub mod decode;
pub mod fake;
pub mod par;
pub mod report;
pub mod solver;
pub mod spread;
