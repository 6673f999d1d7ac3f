//! The backend choice of the binaries (`--backend flex|ndarray|wgpu`) and the device it gives.

use burn::prelude::*;

use crate::error::{ModelError, Result};

/// Where tensors live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Backend {
    /// Burn's default CPU backend (fastest on CPU).
    #[default]
    Flex,
    /// The ndarray CPU backend.
    Ndarray,
    /// The GPU through wgpu (needs the `wgpu` cargo feature).
    Wgpu,
}

impl Backend {
    /// The inference device of this backend (call `.autodiff()` to train).
    pub fn device(self) -> Result<Device> {
        match self {
            Backend::Flex => Ok(Device::flex()),
            // Deprecated upstream, kept because users asked for it.
            #[allow(deprecated)]
            Backend::Ndarray => Ok(Device::ndarray()),
            Backend::Wgpu => Err(ModelError::BackendUnavailable(
                "this binary was built without the `wgpu` feature; rebuild with `--features wgpu`"
                    .into(),
            )),
        }
    }
}
