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
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => wgpu_device(),
            #[cfg(not(feature = "wgpu"))]
            Backend::Wgpu => Err(ModelError::BackendUnavailable(
                "this binary was built without the `wgpu` feature; rebuild with `--features wgpu`"
                    .into(),
            )),
        }
    }
}

/// wgpu's default adapter, checked by one tiny round trip: wgpu panics deep inside when no adapter
/// exists, which becomes an error that says what to install.
#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device> {
    let device = Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
    let probe = device.clone();
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(move || {
        Tensor::<1>::from_floats([1.0], &probe)
            .add_scalar(1.0)
            .into_data()
    });
    std::panic::set_hook(quiet);
    match result {
        Ok(_) => Ok(device),
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown failure".into());
            Err(ModelError::BackendUnavailable(format!(
                "wgpu found no usable GPU adapter ({why}); install a Vulkan driver (a GPU's, or \
                 Mesa's software one: `apt-get install mesa-vulkan-drivers libvulkan1`)"
            )))
        }
    }
}
