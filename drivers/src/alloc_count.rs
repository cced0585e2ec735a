//! A counting global allocator for no-allocation tests: it counts, per thread, the
//! allocations a thread makes between [`arm`] and [`disarm`], and otherwise delegates to the
//! system allocator unchanged. The count lives in the thread itself, so tests running in
//! parallel (or other threads of the same test) can neither add to it nor reset it. Install
//! it in a test binary, arm it on the thread under test after its start-up, and disarm it
//! after the part that must not allocate; `disarm` returns the count:
//!
//! ```no_run
//! use pace_drivers::alloc_count::{self, CountingAllocator};
//!
//! #[global_allocator]
//! static ALLOCATOR: CountingAllocator = CountingAllocator;
//!
//! alloc_count::arm();
//! let v = [0u8; 16]; // no heap
//! assert_eq!(alloc_count::disarm(), 0);
//! # let _ = v;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The allocator (a unit struct; install with `#[global_allocator]`).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

thread_local! {
    // Const-initialised cells: reading them never allocates, so the allocator may.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

/// Counts this thread's allocations from zero, from now on.
pub fn arm() {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
}

/// Stops counting and returns this thread's allocations since [`arm`].
pub fn disarm() -> u64 {
    ARMED.with(|a| a.set(false));
    COUNT.with(Cell::get)
}

fn note() {
    // `try_with`: the thread-locals may already be gone during thread teardown.
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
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
