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

/// wgpu's default adapter, checked once per process by a tiny round trip: wgpu panics deep inside
/// when no adapter exists, which becomes an error that says what to install. (Once, because the probe
/// silences the process-wide panic hook while it runs; concurrent probes would leave it silenced.)
#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device> {
    static PROBE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    let device = Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
    let probe = device.clone();
    let outcome = PROBE.get_or_init(move || {
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let result = std::panic::catch_unwind(move || {
            Tensor::<1>::from_floats([1.0], &probe)
                .add_scalar(1.0)
                .into_data()
        });
        std::panic::set_hook(hook);
        result.map(|_| ()).map_err(|panic| {
            panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown failure".into())
        })
    });
    match outcome {
        Ok(()) => Ok(device),
        Err(why) => Err(ModelError::BackendUnavailable(format!(
            "wgpu found no usable GPU adapter ({why}); install a Vulkan driver (a GPU's, or Mesa's \
             software one: `apt-get install mesa-vulkan-drivers libvulkan1`)"
        ))),
    }
}
