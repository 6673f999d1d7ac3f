//! `setup_threads` in a process of its own (it configures rayon's global pool once).

use std::hint::black_box;

use rayon::prelude::*;
use ronet_model::backend::setup_threads;

/// 1e-30 × 1e-10 = 1e-40, below f32's smallest normal number (1.2e-38).
fn subnormal_product() -> f32 {
    black_box(1e-30f32) * black_box(1e-10f32)
}

#[test]
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
fn subnormals_flush_to_zero_here_and_on_the_rayon_workers_and_this_thread_is_worker_0() {
    assert!(subnormal_product() > 0.0, "subnormals already flushed");
    assert_eq!(rayon::current_thread_index(), None);
    assert!(setup_threads(), "the global pool had already started");
    // The caller is one of the pool's workers: its parallel loops are not injected from outside.
    assert_eq!(rayon::current_thread_index(), Some(0));
    assert_eq!(subnormal_product(), 0.0);
    let on_workers: Vec<f32> = (0..256)
        .into_par_iter()
        .map(|_| subnormal_product())
        .collect();
    assert!(on_workers.iter().all(|&v| v == 0.0), "{on_workers:?}");
    // Normal numbers are untouched.
    assert_eq!(black_box(1e-20f32) * black_box(1e-10f32), 1e-30);
}
