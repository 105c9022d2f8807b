//! Marks code that runs inside a library, so a counting global allocator (the allocation
//! test and bench) can tell tract's, iceoryx2's and the inline planner's allocations from the
//! rest of the runtime's.
//! Costs one thread-local write on entry and exit.

use std::cell::Cell;

/// Whose allocations a section holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    /// tract: tensor creation and `plan.run` (≈100–300 allocations per run).
    Tract,
    /// iceoryx2: `loan_uninit` allocates one small shared-state cell per sample (0.10).
    Ipc,
    /// The route planner when it runs on the control thread (lockstep only: A*'s open list
    /// and the path). In real time it runs on its own thread.
    Planner,
}

thread_local! {
    static TRACT: Cell<u32> = const { Cell::new(0) };
    static IPC: Cell<u32> = const { Cell::new(0) };
    static PLANNER: Cell<u32> = const { Cell::new(0) };
}

/// Guard: while alive, allocations on this thread are attributed to `owner`.
pub struct Section(Owner);

impl Section {
    pub fn enter(owner: Owner) -> Self {
        cell(owner, |c| c.set(c.get() + 1));
        Section(owner)
    }
}

fn cell<R>(owner: Owner, f: impl FnOnce(&Cell<u32>) -> R) -> Option<R> {
    match owner {
        Owner::Tract => TRACT.try_with(f).ok(),
        Owner::Ipc => IPC.try_with(f).ok(),
        Owner::Planner => PLANNER.try_with(f).ok(),
    }
}

impl Drop for Section {
    fn drop(&mut self) {
        cell(self.0, |c| c.set(c.get().saturating_sub(1)));
    }
}

/// The library the current thread is inside, if any.
pub fn current() -> Option<Owner> {
    if cell(Owner::Tract, |c| c.get() > 0).unwrap_or(false) {
        Some(Owner::Tract)
    } else if cell(Owner::Ipc, |c| c.get() > 0).unwrap_or(false) {
        Some(Owner::Ipc)
    } else if cell(Owner::Planner, |c| c.get() > 0).unwrap_or(false) {
        Some(Owner::Planner)
    } else {
        None
    }
}
