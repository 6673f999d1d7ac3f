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
                "this binary was built without the `wgpu` feature; rebuild with `cargo build --release --workspace --features ronet-train/wgpu`"
                    .into(),
            )),
        }
    }
}

/// Sets up the process's threads for the CPU backends; call it first in `main`, before anything
/// uses rayon. Returns false when rayon's global pool had already started (then only the first
/// part holds, for this thread).
///
/// 1. This thread and rayon's worker threads (the CPU backends compute on them) flush subnormal
///    floats to zero: x86 FTZ + DAZ, aarch64 FZ, as PyTorch's `set_flush_denormal(True)`. Training
///    drives some values into the subnormal range (which ones was not isolated), where arithmetic
///    on them is many times slower: a `synth.toml` run fell from 2.3 to 1.0 pairs/s within an hour,
///    and a fresh process resumed from its checkpoint ran at 1.06 too (2.0–2.1 with the flush).
///    Values below 1.2e-38 become 0, which changes no result measurably.
/// 2. This thread becomes worker 0 of the global pool (`use_current_thread`), so the ops' parallel
///    loops split from the thread that issues them instead of being injected from outside while it
///    waits: ×1.1 the pairs/s of a `small` training step on 2 cores (docs/history.md). The
///    training steps still all run on this one thread, which the BatchNorm running statistics need:
///    Burn's `RunningState` keeps one value per thread and averages them, so steps run on
///    whichever worker was free (`rayon::scope` around each step) gave statistics that depended on
///    the machine's load.
pub fn setup_threads() -> bool {
    set_flush_to_zero();
    rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .start_handler(|_| set_flush_to_zero())
        .build_global()
        .is_ok()
}

#[allow(unsafe_code, deprecated)]
fn set_flush_to_zero() {
    // SAFETY: only the flush-to-zero / denormals-are-zero modes change, on this thread; Rust code
    // compiled for IEEE arithmetic then sees 0 where it would have seen a subnormal value.
    #[cfg(target_arch = "x86_64")]
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        _mm_setcsr(_mm_getcsr() | 0x8040);
    }
    #[cfg(target_arch = "aarch64")]
    unsafe {
        let mut fpcr: u64;
        std::arch::asm!("mrs {}, fpcr", out(reg) fpcr);
        std::arch::asm!("msr fpcr, {}", in(reg) fpcr | (1 << 24));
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
