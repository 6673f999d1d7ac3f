//! CAO-RONet's modules, one per file, each an `XConfig::init` + `X::forward` with its shapes.

pub mod aggregation;
pub mod clip_window;
pub mod completion;
pub mod layers;
pub mod mamba;
pub mod pose_head;
pub mod propagation;
pub mod registration;
pub mod set_abstraction;
