//! Marks the code that runs inside tract, so a counting global allocator (in the
//! allocation test and bench) can tell tract's own allocations from the runtime's.
//! Costs one thread-local write on entry and exit.

use std::cell::Cell;

thread_local! {
    static DEPTH: Cell<u32> = const { Cell::new(0) };
}

/// Guard: while alive, allocations on this thread are attributed to tract.
pub struct TractSection(());

impl TractSection {
    pub fn enter() -> Self {
        DEPTH.with(|d| d.set(d.get() + 1));
        TractSection(())
    }
}

impl Drop for TractSection {
    fn drop(&mut self) {
        DEPTH.with(|d| d.set(d.get().saturating_sub(1)));
    }
}

/// True while the current thread is inside a [`TractSection`].
pub fn in_tract() -> bool {
    DEPTH.try_with(|d| d.get() > 0).unwrap_or(false)
}
