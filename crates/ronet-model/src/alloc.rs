//! The memory allocator of ronet's binaries: mimalloc, keeping the memory it has freed for the next
//! allocation instead of handing it back to the system (docs/performance.md, "What makes it fast").
//!
//! A training step allocates and frees the same large tensors (up to ~40 MB) every step. glibc
//! serves blocks over 32 MiB with `mmap` whatever its tuning, and mimalloc's default purges freed
//! memory after a second; either way every step maps fresh pages and the kernel zeroes them (1.2–1.8
//! million page faults in five `small` steps of the profile bench, against ~1,200 when kept). Kept,
//! the pages are reused, for a resident size that stays at its peak (1.66 against 1.34 GB for the
//! profile bench).
//!
//! Each binary declares it:
//!
//! ```text
//! #[global_allocator]
//! static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;
//! ```
//!
//! `MIMALLOC_PURGE_DELAY=<ms>` in the environment still wins (mimalloc reads it at start-up, and
//! only an option not set there takes our default).

#![allow(unsafe_code)] // a `GlobalAlloc`, and calls into mimalloc's and libc's C APIs

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU8, Ordering};

use mimalloc::MiMalloc;

/// `RONET_ALLOCATOR=system` in the environment: the system allocator instead (read once, at the
/// process's first allocation), for before/after measurements of the same binary.
pub const ENV: &std::ffi::CStr = c"RONET_ALLOCATOR";

/// `mi_option_purge_delay`, the 16th entry of `mi_option_t` in mimalloc 3's `mimalloc.h` (the crate
/// names no constant for it): milliseconds before freed memory goes back to the system, −1 = never.
pub const PURGE_DELAY_OPTION: libmimalloc_sys::mi_option_t = 15;
/// Never purge.
pub const KEEP_FREED_MEMORY: std::ffi::c_long = -1;

/// mimalloc with purging off unless the environment says otherwise, or the system allocator under
/// `RONET_ALLOCATOR=system`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Allocator;

const UNDECIDED: u8 = 0;
const MIMALLOC: u8 = 1;
const SYSTEM: u8 = 2;
static CHOICE: AtomicU8 = AtomicU8::new(UNDECIDED);

/// The allocator of this process, decided at its first allocation. Two threads deciding at once
/// read the same environment and agree.
#[inline]
fn choice() -> u8 {
    match CHOICE.load(Ordering::Acquire) {
        UNDECIDED => decide(),
        c => c,
    }
}

#[cold]
fn decide() -> u8 {
    // SAFETY: `getenv` with a NUL-terminated name; its result is read before anything can change
    // the environment (no allocation has happened yet, so no Rust code has run `set_var`).
    // `std::env::var_os` would allocate, and so re-enter this allocator.
    let system = unsafe {
        let value = libc::getenv(ENV.as_ptr());
        !value.is_null() && std::ffi::CStr::from_ptr(value).to_bytes() == b"system"
    };
    let c = if system {
        SYSTEM
    } else {
        // SAFETY: sets one option's default value; mimalloc reads it when it next decides to
        // purge. An option given in the environment (`MIMALLOC_PURGE_DELAY`) keeps its value.
        unsafe { libmimalloc_sys::mi_option_set_default(PURGE_DELAY_OPTION, KEEP_FREED_MEMORY) };
        MIMALLOC
    };
    CHOICE.store(c, Ordering::Release);
    c
}

/// The allocator this process runs on: "mimalloc" or "system".
pub fn name() -> &'static str {
    if choice() == SYSTEM {
        "system"
    } else {
        "mimalloc"
    }
}

// SAFETY: every call is forwarded unchanged to one `GlobalAlloc`, the same one for the whole life
// of the process (the choice never changes once made, and it is made before the first allocation).
unsafe impl GlobalAlloc for Allocator {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        match choice() {
            SYSTEM => unsafe { System.alloc(layout) },
            _ => unsafe { MiMalloc.alloc(layout) },
        }
    }

    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        match choice() {
            SYSTEM => unsafe { System.alloc_zeroed(layout) },
            _ => unsafe { MiMalloc.alloc_zeroed(layout) },
        }
    }

    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        match choice() {
            SYSTEM => unsafe { System.dealloc(ptr, layout) },
            _ => unsafe { MiMalloc.dealloc(ptr, layout) },
        }
    }

    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        match choice() {
            SYSTEM => unsafe { System.realloc(ptr, layout, new_size) },
            _ => unsafe { MiMalloc.realloc(ptr, layout, new_size) },
        }
    }
}

/// mimalloc's current purge delay in milliseconds (−1: freed memory is kept).
pub fn purge_delay_ms() -> std::ffi::c_long {
    // SAFETY: reads one option.
    unsafe { libmimalloc_sys::mi_option_get(PURGE_DELAY_OPTION) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This test binary runs on the system allocator and calls mimalloc only here: option 15 must
    /// read as mimalloc 3's documented purge-delay default (1000 ms) until [`Allocator`] decides,
    /// which pins the option's index, and −1 after.
    #[test]
    fn option_fifteen_is_the_purge_delay_and_the_allocator_turns_it_off() {
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some()
            || std::env::var_os(ENV.to_str().unwrap()).is_some()
        {
            eprintln!("skipped: MIMALLOC_PURGE_DELAY or RONET_ALLOCATOR is set");
            return;
        }
        assert_eq!(purge_delay_ms(), 1000);
        let layout = Layout::from_size_align(64 << 20, 64).unwrap();
        // SAFETY: a zeroed block allocated, read inside its bounds and freed with its layout.
        unsafe {
            let p = Allocator.alloc_zeroed(layout);
            assert!(!p.is_null());
            assert_eq!(*p.add(12_345), 0);
            Allocator.dealloc(p, layout);
        }
        assert_eq!(name(), "mimalloc");
        assert_eq!(purge_delay_ms(), KEEP_FREED_MEMORY);
    }
}
