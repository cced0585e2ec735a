//! A counting global allocator for no-allocation tests: it counts the allocations made by
//! threads that have [`arm`]ed it (and only those), and otherwise delegates to the system
//! allocator unchanged. Install it in a test binary, arm it on the thread under test
//! after its start-up, disarm it after the part that must not allocate, read [`count`]:
//!
//! ```no_run
//! use pace_drivers::alloc_count::{self, CountingAllocator};
//!
//! #[global_allocator]
//! static ALLOCATOR: CountingAllocator = CountingAllocator;
//!
//! alloc_count::reset();
//! alloc_count::arm();
//! let v = [0u8; 16]; // no heap
//! alloc_count::disarm();
//! assert_eq!(alloc_count::count(), 0);
//! # let _ = v;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// The allocator (a unit struct; install with `#[global_allocator]`).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

/// Counts this thread's allocations from now on.
pub fn arm() {
    ARMED.with(|a| a.set(true));
}

/// Stops counting this thread's allocations.
pub fn disarm() {
    ARMED.with(|a| a.set(false));
}

/// Allocations counted (all armed threads) since the last [`reset`].
pub fn count() -> u64 {
    ALLOCS.load(Ordering::SeqCst)
}

/// Sets the count to zero.
pub fn reset() {
    ALLOCS.store(0, Ordering::SeqCst);
}

fn note() {
    // `try_with`: the thread-local may already be gone during thread teardown.
    if ARMED.try_with(|a| a.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: delegates every operation to the system allocator unchanged; counting has no
// effect on the returned memory.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}
