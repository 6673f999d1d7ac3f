//! ronet-model: CAO-RONet (Li et al., ICRA 2025) on Burn 0.22.
//!
//! * [`alloc`]: the binaries' memory allocator (mimalloc, keeping freed memory);
//! * [`backend`]: the `--backend` choice and its device;
//! * [`ops`]: FPS, ball query, kNN, and Mamba's selective scan and causal convolution as a backend
//!   extension (Flex, NdArray, Autodiff; the last two with hand-written backwards), with the plain-Rust
//!   reference as oracle;
//! * [`modules`]: set abstraction, local completion, registration, aggregation, Mamba, propagation,
//!   clip-window optimizer, pose heads — one per file;
//! * [`network`]: the whole network ([`CaoRonet`]), per pair and per clip;
//! * [`config`]: sizes, ablation switches and the `paper` / `small` / `tiny` presets, composed of
//!   each module's config and the leaf [`choices`] (norm, grouping, compatibility);
//! * [`loss`]: the paper's loss with learnable weights, quaternion conventions;
//! * [`checkpoint`]: `model.bpk` + `model.toml`, atomic, with clear errors;
//! * [`import`]: the authors' PyTorch `state_dict` into a ronet network; [`parity`]: its outputs
//!   against the parity fixture of the authors' model, module by module;
//! * [`stream`]: streaming and per-sequence inference with the clip window ([`StreamingNetwork`]);
//! * [`summary`]: parameters and FLOPs per module;
//! * [`train_step`]: the authors' training step and clip loop on their network, their names out;
//! * [`training`]: optimizer steps, ronet's loop and the authors', and the parameters and
//!   gradients by name.
//!
//! Model code has no backend type parameter: the backend is the runtime [`Device`](burn::prelude::Device)
//! (`Device::flex()`, `Device::ndarray()`, `.autodiff()` for training).

pub mod alloc;
pub mod backend;
pub mod batch;
pub mod checkpoint;
pub mod choices;
pub mod config;
pub mod error;
pub mod import;
pub mod loss;
pub mod modules;
pub mod network;
pub mod npy;
#[allow(deprecated)] // the NdArray backend type is deprecated upstream; we still support it
pub mod ops;
pub mod parity;
pub mod pose;
pub mod stream;
pub mod summary;
pub mod train_step;
pub mod training;

pub use backend::Backend;
pub use batch::PairBatch;
pub use config::ModelConfig;
pub use error::{ModelError, Result};
pub use network::CaoRonet;
pub use pose::PoseOutput;
pub use stream::StreamingNetwork;
pub use summary::Summary;
