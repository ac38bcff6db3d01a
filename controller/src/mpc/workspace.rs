//! The controller's storage for horizons up to `N`, [`MpcWorkspace`],
//! with the warm start it carries between solves.

use core::mem::MaybeUninit;

use crate::qp::{QpWorkspace, ROWS_PER_STAGE};

use super::formulation::Stages;

/// All storage of the controller for horizons up to `N`, allocated once and
/// borrowed by every solve. It also carries the warm start between solves.
pub struct MpcWorkspace<const N: usize> {
    pub(super) qp: QpWorkspace<N>,
    pub(super) stages: Stages<N>,
    pub(super) iterate: [[f64; 3]; N],
    pub(super) trial: [[f64; 3]; N],
    pub(super) warm: [[f64; 3]; N],
    /// `N_c` of the stored warm start, 0 for none.
    pub(super) warm_len: usize,
    /// The Levenberg-Marquardt damping the last solve ended with, where the
    /// next warm-started solve starts.
    pub(super) warm_damping: f64,
    /// Consecutive solves that a time budget stopped in their first QP while
    /// moving, answering with the stored plan advanced by one sample or,
    /// from the second on, with a braking plan (see [`SolverSettings::time_budget_ns`](crate::mpc::SolverSettings::time_budget_ns)).
    pub(super) stale_steps: u32,
    /// `(N_p, N_c)` of the last complete QP build, whose position,
    /// acceleration and jerk rows the QP still holds; `(0, 0)` for none.
    pub(super) qp_rows_for: (usize, usize),
    pub(super) scratch: [[f64; 3]; N],
    pub(super) saved_row_multipliers: [[f64; ROWS_PER_STAGE]; N],
    pub(super) saved_bound_multipliers: [[f64; 3]; N],
}

impl<const N: usize> MpcWorkspace<N> {
    /// A pristine workspace in static memory, the source of
    /// [`init_in_place`](Self::init_in_place).
    const PRISTINE: Self = Self::new();

    /// A zeroed workspace without warm start. `const`, so that it can be a
    /// `static`. As a value it passes through the stack, which a 1 MB
    /// workspace may overflow (`Box::new(MpcWorkspace::<40>::new())` does on
    /// a 2 MB thread); on the heap use [`init_in_place`](Self::init_in_place).
    pub const fn new() -> Self {
        MpcWorkspace {
            qp: QpWorkspace::new(),
            stages: Stages::new(),
            iterate: [[0.0; 3]; N],
            trial: [[0.0; 3]; N],
            warm: [[0.0; 3]; N],
            warm_len: 0,
            warm_damping: 0.0,
            stale_steps: 0,
            qp_rows_for: (0, 0),
            scratch: [[0.0; 3]; N],
            saved_row_multipliers: [[0.0; ROWS_PER_STAGE]; N],
            saved_bound_multipliers: [[0.0; 3]; N],
        }
    }

    /// Initializes `slot` as [`new`](Self::new) would, copying from static
    /// memory, so that no workspace-sized temporary lands on the stack. With
    /// `std`:
    ///
    /// ```
    /// use controller::mpc::MpcWorkspace;
    /// let mut slot = Box::<MpcWorkspace<40>>::new_uninit();
    /// MpcWorkspace::init_in_place(&mut slot);
    /// // SAFETY: `init_in_place` initialized every byte.
    /// let workspace: Box<MpcWorkspace<40>> = unsafe { slot.assume_init() };
    /// assert!(workspace.last_solution().is_empty());
    /// ```
    pub fn init_in_place(slot: &mut MaybeUninit<Self>) -> &mut Self {
        // A reference to an associated constant is promoted to a `'static`
        // in read-only memory.
        let pristine: &'static Self = &Self::PRISTINE;
        // SAFETY: `pristine` is a valid, initialized `Self` that does not
        // overlap `slot`; the type has no `Drop` and no interior mutability,
        // so a bitwise copy is a second valid value, after which `slot` is
        // initialized.
        unsafe {
            core::ptr::copy_nonoverlapping(pristine, slot.as_mut_ptr(), 1);
            slot.assume_init_mut()
        }
    }

    /// Returns the workspace to the state [`new`](Self::new) gives (no warm
    /// start, no QP working set), in place, without a stack temporary.
    pub fn reset(&mut self) {
        let pristine: &'static Self = &Self::PRISTINE;
        // SAFETY: both are valid values of a type without `Drop` or interior
        // mutability, and a `&mut` cannot alias the static; overwriting one
        // bitwise with the other leaves a valid value.
        unsafe { core::ptr::copy_nonoverlapping(pristine, self, 1) }
    }

    /// Forgets the warm start, e.g. after the robot was moved by hand: the
    /// previous solution and the QP's working set. The next solve then
    /// depends only on its inputs, as in a fresh workspace.
    pub fn forget_warm_start(&mut self) {
        self.warm_len = 0;
        self.qp.forget_working_set();
    }

    /// The QP of the last SQP iteration or [`linearize`](super::linearize) call.
    pub fn qp(&self) -> &QpWorkspace<N> {
        &self.qp
    }

    /// The full input sequence `u_0..u_{N_c-1}` of the last solve.
    pub fn last_solution(&self) -> &[[f64; 3]] {
        self.warm.get(..self.warm_len).unwrap_or(&[])
    }
}

impl<const N: usize> Default for MpcWorkspace<N> {
    fn default() -> Self {
        Self::new()
    }
}
