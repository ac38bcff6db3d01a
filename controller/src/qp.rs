//! Dense convex QP solver for the condensed MPC subproblems, allocation-free.
//!
//! # Problem
//!
//! ```text
//! minimize    ½ xᵀ H x + fᵀ x + Σ_{soft i} ρ_i · s_i
//! subject to  lb ≤ x ≤ ub                                  (bounds, hard, may be ±inf)
//!             lower_i ≤ a_iᵀ x ≤ upper_i                    (hard rows)
//!             lower_i − s_i ≤ a_iᵀ x ≤ upper_i + s_i, s ≥ 0  (soft rows, exact L1 penalty)
//! ```
//!
//! with H symmetric positive definite. The slacks are not variables: a soft
//! row costs `ρ_i · dist(a_iᵀ x, [lower_i, upper_i])`, whose dual is a
//! multiplier bounded by `|λ_i| ≤ ρ_i`.
//!
//! # Method: dual active set on bounded multipliers
//!
//! The solver works on the dual problem, in the spirit of Goldfarb–Idnani and
//! of DAQP (Arnström, Bemporad, Axehill, "A dual active-set solver for
//! embedded quadratic programming using recursive LDLᵀ updates", IEEE TAC
//! 2022). Eliminating x, the dual is
//!
//! ```text
//! minimize_λ  ½ (f + Aᵀλ)ᵀ H⁻¹ (f + Aᵀλ) + Σ_i σ_i(λ_i),   |λ_i| ≤ ρ_i for soft rows,
//! ```
//!
//! where `σ_i(λ) = upper_i·λ` for `λ ≥ 0` and `lower_i·λ` for `λ ≤ 0`
//! (`A` stacks the rows and the unit vectors of the bounds), and
//! `x(λ) = −H⁻¹ (f + Aᵀλ)`. Each multiplier is either zero (constraint
//! inactive), free with a fixed sign (*working*: the constraint holds with
//! equality on one side), or held at `±ρ_i` (*saturated*: the soft row is
//! violated and contributes the fixed term `±ρ_i a_i` to the linear cost).
//! That makes the dual a bound-constrained convex QP, solved by a primal
//! active-set method on λ (Lawson–Hanson style):
//!
//! 1. minimise over the working multipliers with the others fixed; if the
//!    minimiser leaves the allowed range, step towards it until the first
//!    multiplier hits zero (it leaves the working set) or `±ρ` (it becomes
//!    saturated);
//! 2. otherwise accept it, form x and add the most violated constraint (a
//!    row, a bound, or a saturated soft row that has become satisfied), the
//!    side chosen by the sign of the violation;
//! 3. stop when nothing is violated by more than [`QpSettings::tolerance`].
//!
//! Why this method: the MPC subproblems are small (n ≤ 120, typically
//! 15..39) and dense with many rows of which few are active, so a method
//! whose work grows with the number of *active* constraints and which starts
//! from the unconstrained minimiser is fastest; it needs one Cholesky of H
//! per QP and nothing per inactive row except a dot product per iteration;
//! it warm-starts trivially from the previous working set (the SQP solves a
//! sequence of nearby QPs); and its iterates stay dual feasible, so the
//! exact L1 penalty costs nothing but a box on the multipliers.
//!
//! Linear algebra: `H = L Lᵀ` once per solve (stored as the row-major upper
//! factor `Lᵀ`, so all triangular loops are contiguous; after an optimal
//! solve, a next one on the same H and rows keeps it and the working set's
//! factors, see [`QpWorkspace::reset_limits`]; for the condensed MPC
//! Hessian's block pattern, the MPC has it computed in a block-semiseparable
//! form instead, `O(n)` to compute and to solve with, see
//! `QpWorkspace::factor_semiseparable_hessian`); each working
//! constraint keeps `v_i = L⁻¹ a_i` (computed once, when it enters), and the
//! working-set matrix `M = V Vᵀ = A_W H⁻¹ A_Wᵀ` is kept both explicitly and
//! as an LDLᵀ factorization updated by row appends and by deletions with a
//! rank-one update, `O(k²)` per change (k working constraints). Saturated
//! soft rows only enter through `L⁻¹ (f + Σ ±ρ_i a_i)`, updated in `O(k)`
//! when one saturates. Two further measures keep iterations cheap and
//! accurate: violations are checked lazily (a constraint whose slack at its
//! last evaluation exceeds how far x has moved since cannot be violated and
//! is skipped), and x is refined on the working set after each update
//! (forming x cancels terms of size ρ‖a‖, up to 1e7 in the MPC, so the
//! working rows' residuals are removed by one more solve with M).
//!
//! A constraint whose `v` is (numerically) in the span of the working
//! set is never appended: the solver takes a dual ray step instead, which
//! keeps x fixed and moves multipliers until one leaves (Goldfarb–Idnani's
//! partial step); if no multiplier can block, the hard constraints are
//! inconsistent and the status is [`QpStatus::Infeasible`]. Soft rows always
//! block at `±ρ`, so only hard rows and bounds can make a problem infeasible.
//! Every loop is bounded by [`QpSettings::max_iterations`].
//!
//! # Sign convention
//!
//! Multipliers satisfy `H x + f + Σ_rows λ_i a_i + λ_bounds = 0`, with
//! `λ_i > 0` when the upper side is active and `λ_i < 0` for the lower side;
//! soft rows satisfy `|λ_i| ≤ ρ_i`.
//!
//! # Memory
//!
//! [`QpWorkspace`] holds every buffer in nested fixed arrays sized by `N`
//! only (`[[f64; 3]; N]` flattened, since stable Rust cannot write
//! `[f64; 3 * N]`). For `N = 40` it is 1 093 296 bytes (checked by a test
//! with `core::mem::size_of`): too large for small stacks, so callers put it
//! in a `Box` or a `static`. Matrices are stored compactly with stride n, so
//! the solver only touches `O(n² + m n)` of it. Each row also records the
//! range that was written ([`QpWorkspace::row_segment_mut`]); `reset` zeroes
//! only those ranges and the solver scans only them. For the MPC at the
//! baseline ξ (n = 39, m = 189, rows touching one to three stages or a
//! prefix of the horizon) that replaced a 60 kB memset per SQP iteration,
//! 8 % of a solve's instructions in the worst-case bench's profile.

mod factor;
mod semiseparable;
#[cfg(test)]
mod tests;

use factor::{
    all_finite, axpy, backward_substitution_transposed, cholesky, dot, forward_substitution,
    ldl_append, ldl_remove, ldl_solve,
};

/// Rows a QP may have per horizon stage of capacity: position 3 + acceleration 3 + jerk 3 + EE velocity 3.
pub const ROWS_PER_STAGE: usize = 12;

/// Constraints per stage of capacity: the rows plus the three variable bounds.
const CONSTRAINTS_PER_STAGE: usize = ROWS_PER_STAGE + 3;

/// A working-set row is appended only if its new LDLᵀ pivot exceeds this
/// fraction of its diagonal entry (the squared sine of its angle to the span
/// of the working set, in the H⁻¹ metric); otherwise it is treated as
/// linearly dependent.
const DEPENDENCY_TOLERANCE: f64 = 1e-12;

/// Relative tolerance on the sign and box of multipliers: a minimiser whose
/// multiplier is wrong by less than this (times the largest multiplier) is
/// accepted and clipped, so rounding noise cannot make constraints cycle in
/// and out of the working set.
const DUAL_TOLERANCE: f64 = 1e-12;

/// Passes of iterative refinement of x on the working set (each one is
/// `O(k n + n²)`; one usually suffices, the second catches a poor LDLᵀ).
const REFINEMENT_PASSES: usize = 2;

/// Whether a row is a hard constraint or carries an exact L1 penalty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Softness {
    /// The row must hold; its multiplier is unbounded.
    Hard,
    /// The row may be violated at cost `l1_weight · violation`; its
    /// multiplier is bounded by `l1_weight` in magnitude. Must be finite and
    /// positive.
    Soft {
        /// Penalty ρ per unit of violation.
        l1_weight: f64,
    },
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSettings {
    /// Cap on active-set iterations (each adds, drops or exchanges one
    /// constraint). Default 1000: the MPC problems need a few to a few dozen.
    pub max_iterations: u32,
    /// Largest accepted violation of a constraint, measured as distance in x
    /// (violation divided by the row norm; bounds unscaled). Default 1e-9.
    pub tolerance: f64,
    /// Start from the previous working set when the dimensions are unchanged.
    /// Default true.
    pub warm_start: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 1000,
            tolerance: 1e-9,
            warm_start: true,
        }
    }
}

/// Outcome of a solve. A status is a result, not an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// All constraints hold within the tolerance and the multipliers are optimal.
    Optimal,
    /// [`QpSettings::max_iterations`] was reached; the solution is the last
    /// iterate (dual feasible, possibly primal infeasible).
    IterationLimit,
    /// The hard rows and bounds admit no point.
    Infeasible,
    /// H is not positive definite, or the data is not a finite convex QP;
    /// [`QpWorkspace::last_error`] tells which.
    NotConvex,
}

/// Summary of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpReport {
    /// How the solve ended.
    pub status: QpStatus,
    /// Active-set iterations used.
    pub iterations: u32,
    /// Full objective at the returned x, including the L1 penalties.
    pub objective: f64,
    /// Constraints with a nonzero multiplier (working plus saturated soft rows).
    pub active_constraints: usize,
}

/// Invalid input to the QP workspace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpError {
    /// More variables than the capacity `3 N`.
    TooManyVariables {
        /// Variables asked for.
        requested: usize,
        /// Capacity of the workspace.
        capacity: usize,
    },
    /// More rows than the capacity `ROWS_PER_STAGE · N`.
    TooManyRows {
        /// Rows asked for.
        requested: usize,
        /// Capacity of the workspace.
        capacity: usize,
    },
    /// A row index at or past the number of rows.
    RowOutOfRange {
        /// Index given.
        row: usize,
        /// Rows of the current problem.
        rows: usize,
    },
    /// A row with `lower > upper`, `lower = +inf` or `upper = −inf`.
    InvertedRowLimits {
        /// Offending row.
        row: usize,
    },
    /// A NaN anywhere, an infinite entry of H, f or a row, or a row whose
    /// squared norm overflows.
    NonFiniteData,
    /// A slice passed to [`QpWorkspace::store_solution`] has the wrong length.
    LengthMismatch,
    /// A variable with `lb > ub`, `lb = +inf` or `ub = −inf` (reported by
    /// [`QpWorkspace::try_solve`]; `solve` turns it into `Infeasible`).
    InvertedBounds {
        /// Offending variable.
        variable: usize,
    },
    /// A soft row whose L1 weight is not finite and positive.
    InvalidL1Weight {
        /// Offending row.
        row: usize,
    },
    /// H failed the Cholesky test (not positive definite).
    NotPositiveDefinite,
    /// The iteration produced a non-finite number, or the objective at the
    /// solution overflowed (data of extreme magnitude).
    NumericalFailure,
}

/// A QP subproblem solver the SQP can use: the built-in one, or a reference (clarabel, in tuner).
pub trait QpBackend<const N: usize> {
    /// Solves the QP held by `qp` and leaves x and the multipliers in it.
    fn solve(&mut self, qp: &mut QpWorkspace<N>, settings: &QpSettings) -> QpReport;

    /// As [`solve`](Self::solve), but `stop` is asked before each
    /// iteration whether to give up (status [`QpStatus::IterationLimit`],
    /// the working set kept for the next solve's warm start). A backend that
    /// cannot stop early solves to the end; that is the default.
    fn solve_interruptible(
        &mut self,
        qp: &mut QpWorkspace<N>,
        settings: &QpSettings,
        stop: &mut dyn FnMut() -> bool,
    ) -> QpReport {
        let _ = stop;
        self.solve(qp, settings)
    }
}

/// The built-in dual active-set solver as a backend (zero-sized).
#[derive(Clone, Copy, Debug, Default)]
pub struct BuiltinQp;

impl<const N: usize> QpBackend<N> for BuiltinQp {
    fn solve(&mut self, qp: &mut QpWorkspace<N>, settings: &QpSettings) -> QpReport {
        qp.solve(settings)
    }

    fn solve_interruptible(
        &mut self,
        qp: &mut QpWorkspace<N>,
        settings: &QpSettings,
        stop: &mut dyn FnMut() -> bool,
    ) -> QpReport {
        qp.solve_interruptible(settings, stop)
    }
}

/// Which side of a two-sided constraint is active.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Lower,
    Upper,
}

impl Side {
    /// Sign of the multiplier when this side is active.
    fn sign(self) -> f64 {
        match self {
            Side::Lower => -1.0,
            Side::Upper => 1.0,
        }
    }
}

/// Role of one constraint (row or bound) in the dual iteration; persists
/// between solves for the warm start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ConstraintState {
    /// Multiplier zero.
    Inactive,
    /// Multiplier free with the side's sign, constraint held with equality.
    Working(Side),
    /// Soft row with multiplier at `±ρ`, violated on that side.
    Saturated(Side),
}

/// Where a working multiplier goes when it leaves the working set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Exit {
    /// It reached zero.
    ToZero,
    /// It reached `±ρ` (soft rows only).
    ToSaturation,
}

type Vector<const N: usize> = [[f64; 3]; N];
type Matrix<const N: usize> = [[[[f64; 3]; N]; 3]; N];
type RowVector<const N: usize> = [[f64; ROWS_PER_STAGE]; N];
type RowIndex<const N: usize> = [[u32; ROWS_PER_STAGE]; N];
type RowMatrix<const N: usize> = [[[[f64; 3]; N]; ROWS_PER_STAGE]; N];

fn vec_flat<const N: usize>(v: &Vector<N>) -> &[f64] {
    v.as_flattened()
}
fn vec_flat_mut<const N: usize>(v: &mut Vector<N>) -> &mut [f64] {
    v.as_flattened_mut()
}
fn matrix_flat<const N: usize>(v: &Matrix<N>) -> &[f64] {
    v.as_flattened().as_flattened().as_flattened()
}
fn matrix_flat_mut<const N: usize>(v: &mut Matrix<N>) -> &mut [f64] {
    v.as_flattened_mut().as_flattened_mut().as_flattened_mut()
}

/// Buffers of the solver. Only the factors (`cholesky`, `ldl`, `ldl_diag`,
/// `basis`, `gram`) and the row data (`row_scale`, `row_first`, `row_end`)
/// carry over between solves, and only while
/// [`QpWorkspace::factors_current`] and [`QpWorkspace::stale_rows`] say
/// they match the data.
struct Scratch<const N: usize> {
    cholesky: Matrix<N>,
    ldl: Matrix<N>,
    ldl_diag: Vector<N>,
    /// Row p holds `L⁻¹ a` of the p-th working constraint.
    basis: Matrix<N>,
    /// `L⁻¹ (f + Σ_saturated λ_i a_i)`: the part of `L⁻¹ (f + Aᵀλ)` not owned by the working set.
    fixed: Vector<N>,
    /// `M_WW = V Vᵀ` of the working set (stride n), kept next to its LDLᵀ
    /// so products with a leaving constraint cost O(k), not O(k n).
    gram: Matrix<N>,
    /// `v_pᵀ fixed` per working constraint, updated whenever `fixed` changes.
    fixed_products: Vector<N>,
    working_multipliers: Vector<N>,
    candidate: Vector<N>,
    direction: Vector<N>,
    column: Vector<N>,
    entering: Vector<N>,
    row_scale: RowVector<N>,
    /// Scaled slack of each constraint at its last evaluation, and the drift then.
    slack: [[f64; CONSTRAINTS_PER_STAGE]; N],
    stamp: [[f64; CONSTRAINTS_PER_STAGE]; N],
    previous_x: Vector<N>,
    row_first: RowIndex<N>,
    row_end: RowIndex<N>,
}

/// All storage of one QP of capacity N (variables ≤ 3N, rows ≤ ROWS_PER_STAGE·N), allocated once.
///
/// Storage uses nested fixed arrays sized by N only, because stable Rust
/// cannot write `[f64; 3 * N]`. Fill it with [`reset`](Self::reset), the
/// `*_mut` accessors and [`set_row_limits`](Self::set_row_limits), then call
/// [`solve`](Self::solve) (or a [`QpBackend`]).
pub struct QpWorkspace<const N: usize> {
    variables: usize,
    rows: usize,
    hessian: Matrix<N>,
    linear: Vector<N>,
    lower_bounds: Vector<N>,
    upper_bounds: Vector<N>,
    row_coefficients: RowMatrix<N>,
    row_lower: RowVector<N>,
    row_upper: RowVector<N>,
    /// ρ of each row, zero for hard rows.
    row_weight: RowVector<N>,
    solution: Vector<N>,
    row_multipliers: RowVector<N>,
    bound_multipliers: Vector<N>,
    objective: f64,
    last_error: Option<QpError>,
    /// Constraint c < m is row c, c ≥ m is the bound of variable c − m.
    states: [[ConstraintState; CONSTRAINTS_PER_STAGE]; N],
    multipliers: [[f64; CONSTRAINTS_PER_STAGE]; N],
    /// Working constraints in factorization order (first `working_len`).
    working: [[u32; 3]; N],
    working_len: usize,
    /// Row `i < extent_rows` may be nonzero only in
    /// `extent_first[i]..extent_end[i]` (stride `extent_stride`); rows from
    /// `extent_rows` on, and everything past them, are zero. This lets
    /// [`reset`](QpWorkspace::reset) clear only what was written and the
    /// solver scan only the written part of each row.
    extent_first: RowIndex<N>,
    extent_end: RowIndex<N>,
    extent_rows: usize,
    extent_stride: usize,
    /// Whether the scratch holds the factorization of the current H, the
    /// row data derived from the current rows, and the working set's
    /// factors for the current working list: true after an optimal solve,
    /// until H, a row's coefficients or the dimensions change. Then the
    /// next solve starts from the factors instead of recomputing them (see
    /// [`QpWorkspace::reset_limits`]).
    factors_current: bool,
    /// The rows `first..end` whose coefficients changed since `row_scale`,
    /// `row_first` and `row_end` in the scratch were last computed from
    /// them (by a solve that accepted them); empty when all are current.
    /// Rows outside keep their scratch data: a sequence of QPs that renews
    /// a few rows (the MPC's end-effector rows, from one sample to the
    /// next) rescans only those.
    stale_rows: (usize, usize),
    /// Whether the scratch's Cholesky factor is that of the current H
    /// because [`QpWorkspace::hessian_is_positive_definite`] just computed
    /// it: the next solve then skips the factorization. False once H changes
    /// or a solve has started.
    cholesky_current: bool,
    /// What the scratch's `cholesky` buffer holds when a factor is current.
    factor_kind: FactorKind,
    scratch: Scratch<N>,
}

/// The form of H's Cholesky factor in the scratch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FactorKind {
    /// Dense: the row-major upper triangle `Lᵀ`.
    Dense,
    /// The block-semiseparable factor of [`semiseparable`], for Hessians
    /// with its pattern.
    Semiseparable,
}

impl<const N: usize> Default for QpWorkspace<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> QpWorkspace<N> {
    /// Variable capacity.
    pub const MAX_VARIABLES: usize = 3 * N;
    /// Row capacity.
    pub const MAX_ROWS: usize = ROWS_PER_STAGE * N;

    /// An empty workspace (zero variables and rows). Large: callers put it
    /// in a `Box` or a `static` (it is `const`, so a `static` works).
    pub const fn new() -> Self {
        const Z: f64 = 0.0;
        Self {
            variables: 0,
            rows: 0,
            hessian: [[[[Z; 3]; N]; 3]; N],
            linear: [[Z; 3]; N],
            lower_bounds: [[f64::NEG_INFINITY; 3]; N],
            upper_bounds: [[f64::INFINITY; 3]; N],
            row_coefficients: [[[[Z; 3]; N]; ROWS_PER_STAGE]; N],
            row_lower: [[f64::NEG_INFINITY; ROWS_PER_STAGE]; N],
            row_upper: [[f64::INFINITY; ROWS_PER_STAGE]; N],
            row_weight: [[Z; ROWS_PER_STAGE]; N],
            solution: [[Z; 3]; N],
            row_multipliers: [[Z; ROWS_PER_STAGE]; N],
            bound_multipliers: [[Z; 3]; N],
            objective: 0.0,
            last_error: None,
            states: [[ConstraintState::Inactive; CONSTRAINTS_PER_STAGE]; N],
            multipliers: [[Z; CONSTRAINTS_PER_STAGE]; N],
            working: [[0; 3]; N],
            working_len: 0,
            extent_first: [[0; ROWS_PER_STAGE]; N],
            extent_end: [[0; ROWS_PER_STAGE]; N],
            extent_rows: 0,
            extent_stride: 0,
            factors_current: false,
            stale_rows: (0, 0),
            cholesky_current: false,
            factor_kind: FactorKind::Dense,
            scratch: Scratch {
                cholesky: [[[[Z; 3]; N]; 3]; N],
                ldl: [[[[Z; 3]; N]; 3]; N],
                ldl_diag: [[Z; 3]; N],
                basis: [[[[Z; 3]; N]; 3]; N],
                fixed: [[Z; 3]; N],
                gram: [[[[Z; 3]; N]; 3]; N],
                fixed_products: [[Z; 3]; N],
                working_multipliers: [[Z; 3]; N],
                candidate: [[Z; 3]; N],
                direction: [[Z; 3]; N],
                column: [[Z; 3]; N],
                entering: [[Z; 3]; N],
                row_scale: [[Z; ROWS_PER_STAGE]; N],
                slack: [[Z; CONSTRAINTS_PER_STAGE]; N],
                stamp: [[Z; CONSTRAINTS_PER_STAGE]; N],
                previous_x: [[Z; 3]; N],
                row_first: [[0; ROWS_PER_STAGE]; N],
                row_end: [[0; ROWS_PER_STAGE]; N],
            },
        }
    }

    /// Sets the dimensions and clears the data: H, f and the rows zero,
    /// bounds ±inf, all rows hard with ±inf limits. The previous working set
    /// is kept for a warm start if `n` and `m` are unchanged.
    pub fn reset(&mut self, n: usize, m: usize) -> Result<(), QpError> {
        if n > Self::MAX_VARIABLES {
            return Err(QpError::TooManyVariables {
                requested: n,
                capacity: Self::MAX_VARIABLES,
            });
        }
        if m > Self::MAX_ROWS {
            return Err(QpError::TooManyRows {
                requested: m,
                capacity: Self::MAX_ROWS,
            });
        }
        if n != self.variables || m != self.rows {
            self.forget_working_set();
        }
        self.variables = n;
        self.rows = m;
        self.stale_rows = (0, m);
        self.clear_rows(n);
        self.reset_except_rows();
        Ok(())
    }

    /// [`reset`](Self::reset) for the same dimensions that keeps the row
    /// coefficients: H zero and everything [`reset_limits`](Self::reset_limits)
    /// clears. For a sequence of QPs with the same rows and a new H (an SQP
    /// on linear constraints): the next solve skips the rows' scan.
    pub fn reset_except_rows(&mut self) {
        let n = self.variables;
        matrix_flat_mut(&mut self.hessian)[..n * n].fill(0.0);
        self.reset_except_rows_and_hessian();
    }

    /// [`reset_except_rows`](Self::reset_except_rows) that leaves H's
    /// entries as they are (its factors are discarded), for a caller that
    /// writes every one of them next: the MPC, whose Hessian fill covers all
    /// n² entries. Zeroing them first was 1.6 % of a typical MPC solve's
    /// instructions.
    pub(crate) fn reset_except_rows_and_hessian(&mut self) {
        self.factors_current = false;
        self.cholesky_current = false;
        self.reset_limits();
    }

    /// Clears the data that does not enter the factorizations, keeping the
    /// dimensions, H and the row coefficients: f zero, bounds ±inf, all rows
    /// hard with ±inf limits. Fill them again with
    /// [`linear_mut`](Self::linear_mut), [`bounds_mut`](Self::bounds_mut)
    /// and [`set_row_limits`](Self::set_row_limits).
    ///
    /// For a sequence of QPs that share H and the rows (an SQP step that
    /// keeps its Hessian, since the MPC's rows are linear in u): if the last
    /// solve was optimal, the next one reuses its Cholesky factor and the
    /// working set's factorization, and starts from that working set at
    /// the cost of one triangular solve and a product per working
    /// constraint, instead of a factorization and `O(n²)` per constraint.
    pub fn reset_limits(&mut self) {
        let (n, m) = (self.variables, self.rows);
        vec_flat_mut(&mut self.linear)[..n].fill(0.0);
        vec_flat_mut(&mut self.lower_bounds)[..n].fill(f64::NEG_INFINITY);
        vec_flat_mut(&mut self.upper_bounds)[..n].fill(f64::INFINITY);
        self.row_lower.as_flattened_mut()[..m].fill(f64::NEG_INFINITY);
        self.row_upper.as_flattened_mut()[..m].fill(f64::INFINITY);
        self.row_weight.as_flattened_mut()[..m].fill(0.0);
    }

    /// Whether the next solve will reuse the last one's factorizations (see
    /// [`reset_limits`](Self::reset_limits)).
    pub fn reuses_factors(&self) -> bool {
        self.factors_current
    }

    /// Zeroes every row entry that may be nonzero and sets the row stride
    /// to `n`. With an unchanged stride only the recorded extents are
    /// touched: the MPC rebuilds its QP every SQP iteration, and zeroing all
    /// `m × n` entries (60 kB at n = 39) was a sizeable part of the solve.
    fn clear_rows(&mut self, n: usize) {
        let all = self
            .row_coefficients
            .as_flattened_mut()
            .as_flattened_mut()
            .as_flattened_mut();
        let firsts = self.extent_first.as_flattened_mut();
        let ends = self.extent_end.as_flattened_mut();
        let used = self.extent_rows.min(firsts.len());
        let stride = self.extent_stride;
        if stride == n {
            for i in 0..used {
                let (first, end) = (firsts[i] as usize, ends[i] as usize);
                if let Some(part) = all.get_mut(i * stride + first..i * stride + end) {
                    part.fill(0.0);
                }
            }
        } else {
            let written = (used * stride).min(all.len());
            all[..written].fill(0.0);
        }
        firsts[..used].fill(0);
        ends[..used].fill(0);
        self.extent_rows = 0;
        self.extent_stride = n;
    }

    /// Widens the extent of row i (`i < m`) to include `first..end`.
    fn widen_extent(&mut self, i: usize, first: usize, end: usize) {
        let firsts = self.extent_first.as_flattened_mut();
        let ends = self.extent_end.as_flattened_mut();
        let (Some(f), Some(e)) = (firsts.get_mut(i), ends.get_mut(i)) else {
            return;
        };
        if i >= self.extent_rows {
            // Rows past the old count had no extent yet (all zero).
            (*f, *e) = (first as u32, end as u32);
            self.extent_rows = i + 1;
        } else if *f == *e {
            (*f, *e) = (first as u32, end as u32);
        } else {
            *f = (*f).min(first as u32);
            *e = (*e).max(end as u32);
        }
    }

    /// Number of variables n.
    pub fn variables(&self) -> usize {
        self.variables
    }

    /// Number of rows m.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// H, `n × n` row-major; the caller writes the full symmetric matrix
    /// (only its symmetric part is used).
    pub fn hessian_mut(&mut self) -> &mut [f64] {
        let n = self.variables;
        self.factors_current = false;
        self.cholesky_current = false;
        &mut matrix_flat_mut(&mut self.hessian)[..n * n]
    }

    /// f, length n.
    pub fn linear_mut(&mut self) -> &mut [f64] {
        &mut vec_flat_mut(&mut self.linear)[..self.variables]
    }

    /// Variable bounds `(lb, ub)`, length n each; ±inf means unbounded.
    pub fn bounds_mut(&mut self) -> (&mut [f64], &mut [f64]) {
        let n = self.variables;
        (
            &mut vec_flat_mut(&mut self.lower_bounds)[..n],
            &mut vec_flat_mut(&mut self.upper_bounds)[..n],
        )
    }

    /// Coefficients `a_i` of row i, length n; empty for `i ≥ m`.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        self.row_segment_mut(i, 0, self.variables)
    }

    /// Coefficients `first..end` of row i (`end` is capped at n, and `first`
    /// at `end`), for rows known to be zero elsewhere: the rest of the row
    /// keeps its value, zero after [`reset`](Self::reset), and the solver
    /// then only scans this part. Empty for `i ≥ m`.
    pub fn row_segment_mut(&mut self, i: usize, first: usize, end: usize) -> &mut [f64] {
        let n = self.variables;
        if i >= self.rows {
            return &mut [];
        }
        let end = end.min(n);
        let first = first.min(end);
        self.factors_current = false;
        self.stale_rows = if self.stale_rows.0 == self.stale_rows.1 {
            (i, i + 1)
        } else {
            (self.stale_rows.0.min(i), self.stale_rows.1.max(i + 1))
        };
        self.widen_extent(i, first, end);
        let all = self
            .row_coefficients
            .as_flattened_mut()
            .as_flattened_mut()
            .as_flattened_mut();
        &mut all[i * n + first..i * n + end]
    }

    /// Row i's part that may be nonzero, as `(offset, coefficients)`: the
    /// entries of `a_i` outside `offset..offset + len` are zero. After a
    /// solve it is the exact nonzero range; empty for `i ≥ m`.
    pub fn row_support(&self, i: usize) -> (usize, &[f64]) {
        let n = self.variables;
        if i >= self.rows || i >= self.extent_rows {
            return (0, &[]);
        }
        let first = self.extent_first.as_flattened()[i] as usize;
        let end = self.extent_end.as_flattened()[i] as usize;
        let all = self
            .row_coefficients
            .as_flattened()
            .as_flattened()
            .as_flattened();
        (first, all.get(i * n + first..i * n + end).unwrap_or(&[]))
    }

    /// Makes this workspace hold the problem `source` holds: dimensions, H,
    /// f, bounds and every row's coefficients, limits and softness (a
    /// reference solve of the same QP, or a copy to compare against). Like
    /// [`reset`](Self::reset), it keeps the working set only if the
    /// dimensions are unchanged, and starts without factors.
    pub fn copy_problem_from(&mut self, source: &QpWorkspace<N>) -> Result<(), QpError> {
        let (n, m) = (source.variables(), source.rows());
        self.reset(n, m)?;
        self.hessian_mut().copy_from_slice(source.hessian());
        self.linear_mut().copy_from_slice(source.linear());
        let (lb, ub) = source.bounds();
        let (own_lb, own_ub) = self.bounds_mut();
        own_lb.copy_from_slice(lb);
        own_ub.copy_from_slice(ub);
        for i in 0..m {
            let (offset, a) = source.row_support(i);
            self.row_segment_mut(i, offset, offset + a.len())
                .copy_from_slice(a);
            let (_, lower, upper, softness) = source.row(i);
            self.set_row_limits(i, lower, upper, softness)?;
        }
        Ok(())
    }

    /// Sets the limits and softness of row i. Either limit may be infinite
    /// (`lower = −inf` / `upper = +inf`); equal limits make an equality row.
    pub fn set_row_limits(
        &mut self,
        i: usize,
        lower: f64,
        upper: f64,
        softness: Softness,
    ) -> Result<(), QpError> {
        if i >= self.rows {
            return Err(QpError::RowOutOfRange {
                row: i,
                rows: self.rows,
            });
        }
        if lower.is_nan() || upper.is_nan() {
            return Err(QpError::NonFiniteData);
        }
        if lower > upper || lower == f64::INFINITY || upper == f64::NEG_INFINITY {
            return Err(QpError::InvertedRowLimits { row: i });
        }
        let weight = match softness {
            Softness::Hard => 0.0,
            Softness::Soft { l1_weight } => {
                if !(l1_weight > 0.0 && l1_weight.is_finite()) {
                    return Err(QpError::InvalidL1Weight { row: i });
                }
                l1_weight
            }
        };
        self.row_lower.as_flattened_mut()[i] = lower;
        self.row_upper.as_flattened_mut()[i] = upper;
        self.row_weight.as_flattened_mut()[i] = weight;
        Ok(())
    }

    /// x of the last solve (or of [`store_solution`](Self::store_solution)), length n.
    pub fn solution(&self) -> &[f64] {
        &vec_flat(&self.solution)[..self.variables]
    }

    /// Row multipliers, length m: `> 0` upper side active, `< 0` lower side.
    pub fn row_multipliers(&self) -> &[f64] {
        &self.row_multipliers.as_flattened()[..self.rows]
    }

    /// Bound multipliers, length n, same sign convention as the rows.
    pub fn bound_multipliers(&self) -> &[f64] {
        &vec_flat(&self.bound_multipliers)[..self.variables]
    }

    /// Full objective at [`solution`](Self::solution), including `ρ · s`;
    /// `+inf` after a solve that rejected its data.
    pub fn objective(&self) -> f64 {
        self.objective
    }

    /// Why the last solve returned [`QpStatus::NotConvex`] (or `Infeasible`
    /// for inverted bounds); `None` after a solve that accepted its data.
    pub fn last_error(&self) -> Option<QpError> {
        self.last_error
    }

    /// H, `n × n` row-major.
    pub fn hessian(&self) -> &[f64] {
        let n = self.variables;
        &matrix_flat(&self.hessian)[..n * n]
    }

    /// f, length n.
    pub fn linear(&self) -> &[f64] {
        &vec_flat(&self.linear)[..self.variables]
    }

    /// Variable bounds `(lb, ub)`, length n each.
    pub fn bounds(&self) -> (&[f64], &[f64]) {
        let n = self.variables;
        (
            &vec_flat(&self.lower_bounds)[..n],
            &vec_flat(&self.upper_bounds)[..n],
        )
    }

    /// Row i as `(a_i, lower, upper, softness)`; an empty hard row with
    /// infinite limits for `i ≥ m`.
    pub fn row(&self, i: usize) -> (&[f64], f64, f64, Softness) {
        if i >= self.rows {
            return (&[], f64::NEG_INFINITY, f64::INFINITY, Softness::Hard);
        }
        let n = self.variables;
        let all = self
            .row_coefficients
            .as_flattened()
            .as_flattened()
            .as_flattened();
        let weight = self.row_weight.as_flattened()[i];
        let softness = if weight > 0.0 {
            Softness::Soft { l1_weight: weight }
        } else {
            Softness::Hard
        };
        (
            &all[i * n..(i + 1) * n],
            self.row_lower.as_flattened()[i],
            self.row_upper.as_flattened()[i],
            softness,
        )
    }

    /// Every row's limits and L1 weight, `(lower, upper, weight)`, each of
    /// length [`rows`](Self::rows); the weight is zero for hard rows. For
    /// loops over all rows (a KKT test) without [`row`](Self::row)'s
    /// per-row lookups.
    pub fn row_limits(&self) -> (&[f64], &[f64], &[f64]) {
        let m = self.rows;
        (
            &self.row_lower.as_flattened()[..m],
            &self.row_upper.as_flattened()[..m],
            &self.row_weight.as_flattened()[..m],
        )
    }

    /// Checks the data the `*_mut` accessors can write: H, f and the rows
    /// finite (rows also with a finite squared norm, so entries beyond
    /// ~1e154 count as non-finite), bounds not NaN and not inverted.
    pub fn validate(&self) -> Result<(), QpError> {
        self.validate_except_rows()?;
        let problem = self.problem();
        let n = problem.n;
        for i in 0..problem.m {
            let row = &problem.rows[i * n..(i + 1) * n];
            if !dot(row, row).is_finite() {
                return Err(QpError::NonFiniteData);
            }
        }
        Ok(())
    }

    /// [`validate`](Self::validate) without the rows, which the solver checks
    /// while it computes their norms.
    fn validate_except_rows(&self) -> Result<(), QpError> {
        let problem = self.problem();
        if !all_finite(problem.hessian) || !all_finite(problem.linear) {
            return Err(QpError::NonFiniteData);
        }
        for (variable, (&lb, &ub)) in problem
            .lower_bounds
            .iter()
            .zip(problem.upper_bounds)
            .enumerate()
        {
            if lb.is_nan() || ub.is_nan() {
                return Err(QpError::NonFiniteData);
            }
            if lb > ub || lb == f64::INFINITY || ub == f64::NEG_INFINITY {
                return Err(QpError::InvertedBounds { variable });
            }
        }
        Ok(())
    }

    /// Whether H passes the solver's Cholesky test (symmetric part positive
    /// definite with a pivot margin). Uses the solver's scratch memory; if
    /// it passes, the next solve uses the factor it computed instead of
    /// factorizing H again (so a caller that must know before solving, such
    /// as an SQP choosing its Hessian model, pays for one factorization).
    pub fn hessian_is_positive_definite(&mut self) -> bool {
        let n = self.variables;
        self.factors_current = false;
        self.factor_kind = FactorKind::Dense;
        self.cholesky_current = cholesky(
            &matrix_flat(&self.hessian)[..n * n],
            &mut matrix_flat_mut(&mut self.scratch.cholesky)[..n * n],
            n,
        );
        self.cholesky_current
    }

    /// [`hessian_is_positive_definite`](Self::hessian_is_positive_definite)
    /// for a Hessian with the block pattern of the condensed MPC: 3 × 3
    /// blocks, every block above the diagonal in a block column the same
    /// matrix (`H_jl = X_l` for `j < l`). The factor then takes `O(n)` block
    /// operations and so does every solve with it (see the `semiseparable`
    /// module); the next solve uses it. Only the first block row and the
    /// diagonal blocks are read, so a Hessian without the pattern gets a
    /// wrong factor, and the solve a wrong answer: hence crate-private, for
    /// the MPC formulation, which builds H with the pattern. False if n is
    /// not a multiple of 3.
    pub(crate) fn factor_semiseparable_hessian(&mut self) -> bool {
        let n = self.variables;
        self.factors_current = false;
        self.factor_kind = FactorKind::Semiseparable;
        self.cholesky_current = n.is_multiple_of(3)
            && semiseparable::factor(
                &matrix_flat(&self.hessian)[..n * n],
                matrix_flat_mut(&mut self.scratch.cholesky),
                n / 3,
            );
        self.cholesky_current
    }

    /// Solves the QP with the built-in dual active-set method.
    ///
    /// Invalid data gives [`QpStatus::NotConvex`] (inverted bounds give
    /// [`QpStatus::Infeasible`]) with the reason in
    /// [`last_error`](Self::last_error), x and the multipliers zero; use
    /// [`try_solve`](Self::try_solve) to get the error directly.
    pub fn solve(&mut self, settings: &QpSettings) -> QpReport {
        let outcome = self.attempt(settings, None);
        self.report_of(outcome)
    }

    /// As [`solve`](Self::solve), asking `stop` before each active-set
    /// iteration whether to give up: then the status is
    /// [`QpStatus::IterationLimit`] with the last iterate, and the working
    /// set stays for the next solve's warm start, which so resumes the
    /// iteration where it stopped if the data is the same.
    pub fn solve_interruptible(
        &mut self,
        settings: &QpSettings,
        stop: &mut dyn FnMut() -> bool,
    ) -> QpReport {
        let outcome = self.attempt(settings, Some(stop));
        self.report_of(outcome)
    }

    /// The report of a solve's outcome, invalid data as a status.
    fn report_of(&self, outcome: Result<QpReport, QpError>) -> QpReport {
        match outcome {
            Ok(report) => report,
            Err(error) => {
                let status = match error {
                    QpError::InvertedBounds { .. } => QpStatus::Infeasible,
                    _ => QpStatus::NotConvex,
                };
                QpReport {
                    status,
                    iterations: 0,
                    objective: self.objective,
                    active_constraints: 0,
                }
            }
        }
    }

    /// Solves the QP, returning invalid data (including a Hessian that is not
    /// positive definite, [`QpError::NotPositiveDefinite`]) as an error.
    /// After an error x and the multipliers are zero and the objective `+inf`.
    pub fn try_solve(&mut self, settings: &QpSettings) -> Result<QpReport, QpError> {
        self.attempt(settings, None)
    }

    fn attempt(
        &mut self,
        settings: &QpSettings,
        stop: Option<&mut dyn FnMut() -> bool>,
    ) -> Result<QpReport, QpError> {
        let outcome = self
            .validate_except_rows()
            .and_then(|()| self.run(settings, stop));
        match outcome {
            Ok(report) => {
                self.last_error = None;
                Ok(report)
            }
            Err(error) => {
                self.last_error = Some(error);
                self.clear_results();
                self.forget_working_set();
                Err(error)
            }
        }
    }

    /// Stores a solution computed elsewhere (a reference backend) so the SQP
    /// reads it exactly as the built-in solver's; the objective is
    /// recomputed from x. The built-in warm start restarts cold afterwards.
    pub fn store_solution(
        &mut self,
        x: &[f64],
        row_multipliers: &[f64],
        bound_multipliers: &[f64],
    ) -> Result<(), QpError> {
        let (n, m) = (self.variables, self.rows);
        if x.len() != n || row_multipliers.len() != m || bound_multipliers.len() != n {
            return Err(QpError::LengthMismatch);
        }
        if !all_finite(x) || !all_finite(row_multipliers) || !all_finite(bound_multipliers) {
            return Err(QpError::NonFiniteData);
        }
        vec_flat_mut(&mut self.solution)[..n].copy_from_slice(x);
        self.row_multipliers.as_flattened_mut()[..m].copy_from_slice(row_multipliers);
        vec_flat_mut(&mut self.bound_multipliers)[..n].copy_from_slice(bound_multipliers);
        self.objective = self.problem().objective(x);
        self.last_error = None;
        self.forget_working_set();
        Ok(())
    }

    /// Forgets the working set and multipliers, so that the next solve
    /// starts cold whatever was solved before.
    pub fn forget_working_set(&mut self) {
        self.factors_current = false;
        self.states
            .as_flattened_mut()
            .fill(ConstraintState::Inactive);
        self.multipliers.as_flattened_mut().fill(0.0);
        self.working_len = 0;
    }

    fn clear_results(&mut self) {
        vec_flat_mut(&mut self.solution).fill(0.0);
        self.row_multipliers.as_flattened_mut().fill(0.0);
        vec_flat_mut(&mut self.bound_multipliers).fill(0.0);
        self.objective = f64::INFINITY;
    }

    fn problem(&self) -> Problem<'_> {
        let (n, m) = (self.variables, self.rows);
        Problem {
            n,
            m,
            hessian: &matrix_flat(&self.hessian)[..n * n],
            linear: &vec_flat(&self.linear)[..n],
            lower_bounds: &vec_flat(&self.lower_bounds)[..n],
            upper_bounds: &vec_flat(&self.upper_bounds)[..n],
            rows: &self
                .row_coefficients
                .as_flattened()
                .as_flattened()
                .as_flattened()[..m * n],
            row_lower: &self.row_lower.as_flattened()[..m],
            row_upper: &self.row_upper.as_flattened()[..m],
            row_weight: &self.row_weight.as_flattened()[..m],
        }
    }

    /// The solve proper, on validated data.
    fn run(
        &mut self,
        settings: &QpSettings,
        stop: Option<&mut dyn FnMut() -> bool>,
    ) -> Result<QpReport, QpError> {
        let (n, m) = (self.variables, self.rows);
        let reuse = self.factors_current;
        let factored = reuse || self.cholesky_current;
        self.factors_current = false;
        self.cholesky_current = false;
        let problem = Problem {
            n,
            m,
            hessian: &matrix_flat(&self.hessian)[..n * n],
            linear: &vec_flat(&self.linear)[..n],
            lower_bounds: &vec_flat(&self.lower_bounds)[..n],
            upper_bounds: &vec_flat(&self.upper_bounds)[..n],
            rows: &self
                .row_coefficients
                .as_flattened()
                .as_flattened()
                .as_flattened()[..m * n],
            row_lower: &self.row_lower.as_flattened()[..m],
            row_upper: &self.row_upper.as_flattened()[..m],
            row_weight: &self.row_weight.as_flattened()[..m],
        };
        let scratch = &mut self.scratch;
        if !factored {
            self.factor_kind = FactorKind::Dense;
            if !cholesky(
                problem.hessian,
                &mut matrix_flat_mut(&mut scratch.cholesky)[..n * n],
                n,
            ) {
                return Err(QpError::NotPositiveDefinite);
            }
        }
        let factor = Factor {
            kind: self.factor_kind,
            // The semiseparable form takes 6n numbers, more than n² for n < 6.
            data: matrix_flat(&scratch.cholesky),
            hessian: problem.hessian,
            n,
        };
        let mut solver = Solver {
            problem,
            factor,
            ldl: &mut matrix_flat_mut(&mut scratch.ldl)[..n * n],
            ldl_diag: &mut vec_flat_mut(&mut scratch.ldl_diag)[..n],
            basis: &mut matrix_flat_mut(&mut scratch.basis)[..n * n],
            fixed: &mut vec_flat_mut(&mut scratch.fixed)[..n],
            gram: &mut matrix_flat_mut(&mut scratch.gram)[..n * n],
            fixed_products: &mut vec_flat_mut(&mut scratch.fixed_products)[..n],
            working_multipliers: &mut vec_flat_mut(&mut scratch.working_multipliers)[..n],
            candidate: &mut vec_flat_mut(&mut scratch.candidate)[..n],
            direction: &mut vec_flat_mut(&mut scratch.direction)[..n],
            column: &mut vec_flat_mut(&mut scratch.column)[..n],
            entering: &mut vec_flat_mut(&mut scratch.entering)[..n],
            row_scale: &mut scratch.row_scale.as_flattened_mut()[..m],
            slack: &mut scratch.slack.as_flattened_mut()[..m + n],
            stamp: &mut scratch.stamp.as_flattened_mut()[..m + n],
            previous_x: &mut vec_flat_mut(&mut scratch.previous_x)[..n],
            drift: 0.0,
            extent_first: &mut self.extent_first.as_flattened_mut()[..m],
            extent_end: &mut self.extent_end.as_flattened_mut()[..m],
            extent_rows: self.extent_rows,
            row_first: &mut scratch.row_first.as_flattened_mut()[..m],
            row_end: &mut scratch.row_end.as_flattened_mut()[..m],
            x: &mut vec_flat_mut(&mut self.solution)[..n],
            states: &mut self.states.as_flattened_mut()[..m + n],
            multipliers: &mut self.multipliers.as_flattened_mut()[..m + n],
            working: &mut self.working.as_flattened_mut()[..n],
            working_len: 0,
            iterations: 0,
            max_iterations: settings.max_iterations,
            stop,
            tolerance: if settings.tolerance > 0.0 {
                settings.tolerance
            } else {
                0.0
            },
        };
        let (first_stale, end_stale) = self.stale_rows;
        if first_stale < end_stale {
            solver.prepare_rows(first_stale, end_stale.min(m))?;
        }
        self.stale_rows = (0, 0);
        solver.slack.fill(f64::NEG_INFINITY);
        solver.stamp.fill(0.0);
        solver.previous_x.fill(0.0);
        // fixed = L⁻¹ (f + Σ_saturated λ_i a_i): summed in x, then one solve.
        solver.fixed.copy_from_slice(solver.problem.linear);
        if settings.warm_start {
            solver.warm_start_saturated();
        } else {
            solver.cold_start();
        }
        solver.factor.forward(solver.fixed, 0);
        if settings.warm_start {
            if reuse {
                solver.resume_working(self.working_len);
            } else {
                solver.warm_start_working(self.working_len);
            }
        }
        let status = solver.iterate();
        if status != QpStatus::Optimal {
            // The loop stopped between updates of x; an optimal exit has x
            // current and refined already.
            solver.compute_primal();
            solver.refine_primal();
            solver.track_drift();
        }
        let objective = solver.objective();
        let iterations = solver.iterations;
        let working_len = solver.working_len;
        let active = solver.finish_multipliers();
        self.working_len = working_len;

        let row_out = &mut self.row_multipliers.as_flattened_mut()[..m];
        row_out.copy_from_slice(&self.multipliers.as_flattened()[..m]);
        let bound_out = &mut vec_flat_mut(&mut self.bound_multipliers)[..n];
        bound_out.copy_from_slice(&self.multipliers.as_flattened()[m..m + n]);
        // Output multipliers respect the sign convention and the ρ box exactly.
        let states = &self.states.as_flattened()[..m + n];
        let weights = &self.row_weight.as_flattened()[..m];
        for (c, value) in row_out.iter_mut().chain(bound_out.iter_mut()).enumerate() {
            let weight = weights.get(c).copied().unwrap_or(0.0);
            *value = clip_multiplier(*value, states[c], weight);
        }
        if !all_finite(self.solution())
            || !all_finite(self.row_multipliers())
            || !all_finite(self.bound_multipliers())
        {
            return Err(QpError::NumericalFailure);
        }
        self.objective = objective;
        // Finite x of extreme magnitude can still overflow the objective
        // (`½·2·x² + f·x` at f = 1e300 is ∞ − ∞): the data is beyond what
        // doubles can solve, and a NaN objective must not pass as optimal.
        if !self.objective.is_finite() {
            return Err(QpError::NumericalFailure);
        }
        // An optimal exit leaves the working list and its factors in step.
        self.factors_current = status == QpStatus::Optimal;
        Ok(QpReport {
            status,
            iterations,
            objective: self.objective,
            active_constraints: active,
        })
    }
}

/// Clips a multiplier to the sign of its side and to the ρ box of soft rows.
fn clip_multiplier(value: f64, state: ConstraintState, weight: f64) -> f64 {
    let side = match state {
        ConstraintState::Working(side) | ConstraintState::Saturated(side) => side,
        ConstraintState::Inactive => return value,
    };
    let sign = side.sign();
    let magnitude = (sign * value).max(0.0);
    let magnitude = if weight > 0.0 {
        magnitude.min(weight)
    } else {
        magnitude
    };
    sign * magnitude
}

/// Read-only view of the problem data, trimmed to the current dimensions.
struct Problem<'a> {
    n: usize,
    m: usize,
    hessian: &'a [f64],
    linear: &'a [f64],
    lower_bounds: &'a [f64],
    upper_bounds: &'a [f64],
    rows: &'a [f64],
    row_lower: &'a [f64],
    row_upper: &'a [f64],
    row_weight: &'a [f64],
}

impl Problem<'_> {
    /// Limit of constraint c on the given side.
    fn limit(&self, c: usize, side: Side) -> f64 {
        let (lower, upper) = if c < self.m {
            (self.row_lower[c], self.row_upper[c])
        } else {
            (self.lower_bounds[c - self.m], self.upper_bounds[c - self.m])
        };
        match side {
            Side::Lower => lower,
            Side::Upper => upper,
        }
    }

    /// ρ of constraint c, zero if hard (bounds are always hard).
    fn weight(&self, c: usize) -> f64 {
        self.row_weight.get(c).copied().unwrap_or(0.0)
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.n..(i + 1) * self.n]
    }

    /// `½ xᵀ H x + fᵀ x + Σ_soft ρ_i · violation_i`.
    fn objective(&self, x: &[f64]) -> f64 {
        self.objective_on_ranges(x, None, |_| false)
    }

    /// [`objective`](Self::objective), evaluating rows only over their
    /// nonzero ranges `first[i]..end[i]` when given, and skipping the soft
    /// rows `satisfied` proves to hold at x (their violation is zero).
    fn objective_on_ranges(
        &self,
        x: &[f64],
        ranges: Option<(&[u32], &[u32])>,
        satisfied: impl Fn(usize) -> bool,
    ) -> f64 {
        let n = self.n;
        let mut quadratic = 0.0;
        for i in 0..n {
            quadratic += x[i] * dot(&self.hessian[i * n..(i + 1) * n], x);
        }
        let mut penalty = 0.0;
        for i in 0..self.m {
            let weight = self.row_weight[i];
            if weight > 0.0 && !satisfied(i) {
                let (first, end) = match ranges {
                    Some((first, end)) => (first[i] as usize, end[i] as usize),
                    None => (0, self.n),
                };
                let value = dot(&self.row(i)[first..end], &x[first..end]);
                let violation = (value - self.row_upper[i])
                    .max(self.row_lower[i] - value)
                    .max(0.0);
                penalty += weight * violation;
            }
        }
        0.5 * quadratic + dot(self.linear, x) + penalty
    }
}

/// H's Cholesky factor `H = L Lᵀ` in either form, with the solves the
/// iteration needs.
#[derive(Clone, Copy)]
struct Factor<'a> {
    kind: FactorKind,
    data: &'a [f64],
    /// H itself: the semiseparable form reads its first block row.
    hessian: &'a [f64],
    n: usize,
}

impl Factor<'_> {
    /// `b = L⁻¹ b`, knowing that `b[..start]` is zero.
    fn forward(&self, b: &mut [f64], start: usize) {
        match self.kind {
            FactorKind::Dense => forward_substitution(self.data, self.n, b, start),
            FactorKind::Semiseparable => {
                semiseparable::forward_substitution(self.data, self.hessian, self.n / 3, b, start)
            }
        }
    }

    /// `y = L⁻ᵀ y`.
    fn backward_transposed(&self, y: &mut [f64]) {
        match self.kind {
            FactorKind::Dense => backward_substitution_transposed(self.data, self.n, y),
            FactorKind::Semiseparable => semiseparable::backward_substitution_transposed(
                self.data,
                self.hessian,
                self.n / 3,
                y,
            ),
        }
    }
}

/// One solve's state: borrowed problem, scratch and persistent working set.
struct Solver<'a, 's> {
    problem: Problem<'a>,
    factor: Factor<'a>,
    ldl: &'a mut [f64],
    ldl_diag: &'a mut [f64],
    basis: &'a mut [f64],
    fixed: &'a mut [f64],
    gram: &'a mut [f64],
    fixed_products: &'a mut [f64],
    working_multipliers: &'a mut [f64],
    candidate: &'a mut [f64],
    direction: &'a mut [f64],
    column: &'a mut [f64],
    entering: &'a mut [f64],
    row_scale: &'a mut [f64],
    slack: &'a mut [f64],
    stamp: &'a mut [f64],
    previous_x: &'a mut [f64],
    drift: f64,
    extent_first: &'a mut [u32],
    extent_end: &'a mut [u32],
    extent_rows: usize,
    row_first: &'a mut [u32],
    row_end: &'a mut [u32],
    x: &'a mut [f64],
    states: &'a mut [ConstraintState],
    multipliers: &'a mut [f64],
    working: &'a mut [u32],
    working_len: usize,
    iterations: u32,
    max_iterations: u32,
    /// Asked before each iteration whether to give up (see
    /// [`QpWorkspace::solve_interruptible`]).
    stop: Option<&'s mut dyn FnMut() -> bool>,
    tolerance: f64,
}

/// Result of bringing one violated constraint into the dual iteration.
enum AddOutcome {
    /// The constraint is working or saturated (or released to zero); continue.
    Done,
    /// The hard constraints are inconsistent.
    Infeasible,
    /// The iteration cap was hit during ray steps.
    IterationLimit,
}

impl Solver<'_, '_> {
    /// Row norms (for scale-free violations) and nonzero ranges (rows of the
    /// condensed MPC are sparse: differences touch two stages) of rows
    /// `first_row..end_row`, the stale ones.
    ///
    /// This is also where rows are validated: a NaN, an infinity or an
    /// overflowing entry makes the squared norm non-finite.
    fn prepare_rows(&mut self, first_row: usize, end_row: usize) -> Result<(), QpError> {
        let n = self.problem.n;
        for i in first_row..end_row.min(self.problem.m) {
            let row = self.problem.row(i);
            // Only the extent was written; the rest is zero.
            let (start, stop) = if i < self.extent_rows {
                (
                    self.extent_first[i] as usize,
                    (self.extent_end[i] as usize).min(n),
                )
            } else {
                (0, 0)
            };
            let written = row.get(start..stop).unwrap_or(&[]);
            // NaN compares unequal to zero, so it lands inside the range.
            let first = written
                .iter()
                .position(|&v| v != 0.0)
                .map_or(stop, |p| start + p);
            let end = written
                .iter()
                .rposition(|&v| v != 0.0)
                .map_or(first, |p| start + p + 1);
            if i < self.extent_rows {
                self.extent_first[i] = first as u32;
                self.extent_end[i] = end as u32;
            }
            let norm_squared = dot(&row[first..end], &row[first..end]);
            if !norm_squared.is_finite() {
                return Err(QpError::NonFiniteData);
            }
            self.row_scale[i] = if norm_squared > 0.0 {
                1.0 / libm::sqrt(norm_squared)
            } else {
                1.0
            };
            self.row_first[i] = first as u32;
            self.row_end[i] = end as u32;
        }
        Ok(())
    }

    /// `a_cᵀ x` for the current x.
    fn constraint_value(&self, c: usize) -> f64 {
        if c < self.problem.m {
            let (first, end) = (self.row_first[c] as usize, self.row_end[c] as usize);
            dot(&self.problem.row(c)[first..end], &self.x[first..end])
        } else {
            self.x[c - self.problem.m]
        }
    }

    fn scale(&self, c: usize) -> f64 {
        self.row_scale.get(c).copied().unwrap_or(1.0)
    }

    /// `entering = L⁻¹ a_c`.
    fn transform_into_entering(&mut self, c: usize) {
        let m = self.problem.m;
        let start = if c < m {
            self.entering.copy_from_slice(self.problem.row(c));
            self.row_first[c] as usize
        } else {
            self.entering.fill(0.0);
            self.entering[c - m] = 1.0;
            c - m
        };
        self.factor.forward(self.entering, start);
    }

    /// `column[p] = v_pᵀ entering` for the working set; returns `‖entering‖²`.
    fn entering_products(&mut self) -> f64 {
        let n = self.problem.n;
        for p in 0..self.working_len {
            self.column[p] = dot(&self.basis[p * n..(p + 1) * n], self.entering);
        }
        dot(self.entering, self.entering)
    }

    /// Appends constraint c (with `entering = L⁻¹ a_c` already computed) to
    /// the working set if it is independent of it.
    fn try_append(&mut self, c: usize, side: Side, multiplier: f64) -> bool {
        let (n, k) = (self.problem.n, self.working_len);
        let norm_sq = self.entering_products();
        if k >= n {
            return false;
        }
        // Row and column k of the Gram matrix, before ldl_append overwrites `column`.
        for p in 0..k {
            self.gram[k * n + p] = self.column[p];
            self.gram[p * n + k] = self.column[p];
        }
        self.gram[k * n + k] = norm_sq;
        if !ldl_append(
            self.ldl,
            self.ldl_diag,
            n,
            k,
            self.column,
            norm_sq,
            DEPENDENCY_TOLERANCE,
        ) {
            return false;
        }
        self.basis[k * n..(k + 1) * n].copy_from_slice(self.entering);
        self.fixed_products[k] = dot(self.entering, self.fixed);
        self.working[k] = c as u32;
        self.working_multipliers[k] = multiplier;
        self.states[c] = ConstraintState::Working(side);
        self.working_len = k + 1;
        true
    }

    fn cold_start(&mut self) {
        self.states.fill(ConstraintState::Inactive);
        self.multipliers.fill(0.0);
        self.working_len = 0;
    }

    /// Rebuilds the previous working set for the new data: saturated soft
    /// rows at their (new) ±ρ, working constraints in their old order with
    /// their old multipliers clipped to the allowed range, dropping any that
    /// became dependent or lost their limit. Every such start is dual
    /// feasible, which is all the iteration needs.
    ///
    /// This first part restores the saturated soft rows, adding `±ρ a_i` to
    /// `fixed` while it still holds f (in x, before the one solve with L).
    fn warm_start_saturated(&mut self) {
        let n = self.problem.n;
        let total = self.states.len();
        for c in 0..total {
            match self.states[c] {
                ConstraintState::Saturated(side) => {
                    let weight = self.problem.weight(c);
                    if c < self.problem.m && weight > 0.0 && self.problem.limit(c, side).is_finite()
                    {
                        let value = side.sign() * weight;
                        self.multipliers[c] = value;
                        let (first, end) = (self.row_first[c] as usize, self.row_end[c] as usize);
                        let row = &self.problem.rows[c * n..(c + 1) * n];
                        axpy(value, &row[first..end], &mut self.fixed[first..end]);
                    } else {
                        self.states[c] = ConstraintState::Inactive;
                        self.multipliers[c] = 0.0;
                    }
                }
                ConstraintState::Working(_) => {}
                ConstraintState::Inactive => self.multipliers[c] = 0.0,
            }
        }
    }

    /// Second part of the warm start, after `fixed` is formed: the previous
    /// working constraints, in their old order.
    fn warm_start_working(&mut self, previous_len: usize) {
        self.working_len = 0;
        for t in 0..previous_len.min(self.working.len()) {
            let c = self.working[t] as usize;
            let side = match self.states.get(c) {
                Some(ConstraintState::Working(side)) => *side,
                _ => continue,
            };
            self.states[c] = ConstraintState::Inactive;
            if !self.problem.limit(c, side).is_finite() {
                self.multipliers[c] = 0.0;
                continue;
            }
            let value = clip_multiplier(
                self.multipliers[c],
                ConstraintState::Working(side),
                self.problem.weight(c),
            );
            self.multipliers[c] = 0.0;
            self.transform_into_entering(c);
            if !self.try_append(c, side, value) {
                continue;
            }
        }
        // Anything still marked working was not in the list (cannot happen
        // when the list is maintained, but a stale state must not survive).
        let marked = self
            .states
            .iter()
            .filter(|state| matches!(state, ConstraintState::Working(_)))
            .count();
        if marked == self.working_len {
            return;
        }
        for (c, state) in self.states.iter_mut().enumerate() {
            if let ConstraintState::Working(_) = state {
                let listed = self.working[..self.working_len]
                    .iter()
                    .any(|&w| w as usize == c);
                if !listed {
                    *state = ConstraintState::Inactive;
                    self.multipliers[c] = 0.0;
                }
            }
        }
    }

    /// The warm start when H and the rows are those of the last (optimal)
    /// solve: the working list, its basis and its LDLᵀ are still exact, so
    /// only the parts that depend on f and the limits are renewed (each
    /// multiplier clipped to its range, `v_pᵀ fixed`), and a constraint
    /// whose limit became infinite leaves. If the list and the states
    /// disagree (they cannot after an optimal solve), the full warm start
    /// runs instead.
    fn resume_working(&mut self, previous_len: usize) {
        let n = self.problem.n;
        let listed = previous_len.min(self.working.len()).min(n);
        let consistent = self.working[..listed].iter().all(|&c| {
            matches!(
                self.states.get(c as usize),
                Some(ConstraintState::Working(_))
            )
        }) && self
            .states
            .iter()
            .filter(|state| matches!(state, ConstraintState::Working(_)))
            .count()
            == listed;
        if !consistent {
            self.warm_start_working(previous_len);
            return;
        }
        self.working_len = listed;
        let mut p = 0;
        while p < self.working_len {
            let c = self.working[p] as usize;
            let side = match self.states[c] {
                ConstraintState::Working(side) => side,
                _ => Side::Upper,
            };
            if !self.problem.limit(c, side).is_finite() {
                self.remove_working(p, Exit::ToZero);
                continue;
            }
            self.working_multipliers[p] = clip_multiplier(
                self.multipliers[c],
                ConstraintState::Working(side),
                self.problem.weight(c),
            );
            self.multipliers[c] = 0.0;
            self.fixed_products[p] = dot(&self.basis[p * n..(p + 1) * n], self.fixed);
            p += 1;
        }
    }

    /// `x = −L⁻ᵀ (fixed + Σ_working λ_p v_p)`.
    fn compute_primal(&mut self) {
        let n = self.problem.n;
        self.x.copy_from_slice(self.fixed);
        for p in 0..self.working_len {
            axpy(
                self.working_multipliers[p],
                &self.basis[p * n..(p + 1) * n],
                self.x,
            );
        }
        self.factor.backward_transposed(self.x);
        for v in self.x.iter_mut() {
            *v = -*v;
        }
    }

    /// Iterative refinement of x on the working set. Forming x from
    /// `fixed + Σ λ_p v_p` cancels large terms when saturated soft rows with
    /// big ρ‖a‖ are balanced by hard rows, which leaves working constraints
    /// off by far more than the tolerance. The residual `r = A_W x − b_W` is
    /// computed from the original rows and removed by `M δλ = r`,
    /// `λ += δλ`, `x −= L⁻ᵀ V_Wᵀ δλ`: a small correction, computed without
    /// the cancellation.
    fn refine_primal(&mut self) {
        let n = self.problem.n;
        let k = self.working_len;
        let threshold = 1e-2 * self.tolerance;
        for _ in 0..REFINEMENT_PASSES {
            let mut largest: f64 = 0.0;
            for p in 0..k {
                let c = self.working[p] as usize;
                let side = match self.states[c] {
                    ConstraintState::Working(side) => side,
                    _ => Side::Upper,
                };
                let residual = self.constraint_value(c) - self.problem.limit(c, side);
                self.candidate[p] = residual;
                largest = largest.max(residual.abs() * self.scale(c));
            }
            if largest.is_nan() || largest <= threshold {
                return;
            }
            ldl_solve(self.ldl, self.ldl_diag, n, k, self.candidate);
            self.column.fill(0.0);
            for p in 0..k {
                self.working_multipliers[p] += self.candidate[p];
                axpy(
                    self.candidate[p],
                    &self.basis[p * n..(p + 1) * n],
                    self.column,
                );
            }
            self.factor.backward_transposed(self.column);
            for (xi, dx) in self.x.iter_mut().zip(self.column.iter()) {
                *xi -= dx;
            }
        }
    }

    /// Takes working constraint at position p out of the working set.
    fn remove_working(&mut self, p: usize, exit: Exit) {
        let n = self.problem.n;
        let k = self.working_len;
        if p >= k {
            return;
        }
        let c = self.working[p] as usize;
        let side = match self.states[c] {
            ConstraintState::Working(side) => side,
            _ => Side::Upper,
        };
        self.forget_slack(c);
        match exit {
            Exit::ToZero => {
                self.states[c] = ConstraintState::Inactive;
                self.multipliers[c] = 0.0;
            }
            Exit::ToSaturation => {
                let value = side.sign() * self.problem.weight(c);
                self.states[c] = ConstraintState::Saturated(side);
                self.multipliers[c] = value;
                axpy(value, &self.basis[p * n..(p + 1) * n], self.fixed);
                for q in 0..k {
                    self.fixed_products[q] += value * self.gram[q * n + p];
                }
            }
        }
        ldl_remove(self.ldl, self.ldl_diag, n, k, p, self.direction);
        self.working.copy_within(p + 1..k, p);
        self.working_multipliers.copy_within(p + 1..k, p);
        self.fixed_products.copy_within(p + 1..k, p);
        self.basis.copy_within((p + 1) * n..k * n, p * n);
        for q in 0..k {
            self.gram.copy_within(q * n + p + 1..q * n + k, q * n + p);
        }
        self.gram.copy_within((p + 1) * n..k * n, p * n);
        self.working_len = k - 1;
    }

    /// The main dual active-set loop; returns the status.
    fn iterate(&mut self) -> QpStatus {
        loop {
            if self.iterations >= self.max_iterations
                || self.stop.as_mut().is_some_and(|stop| stop())
            {
                return QpStatus::IterationLimit;
            }
            self.iterations += 1;
            if let Some((p, exit, step)) = self.blocking_in_subproblem() {
                for q in 0..self.working_len {
                    self.working_multipliers[q] +=
                        step * (self.candidate[q] - self.working_multipliers[q]);
                }
                self.remove_working(p, exit);
                continue;
            }
            for q in 0..self.working_len {
                let c = self.working[q] as usize;
                self.working_multipliers[q] =
                    clip_multiplier(self.candidate[q], self.states[c], self.problem.weight(c));
            }
            self.compute_primal();
            self.refine_primal();
            self.track_drift();
            let Some((c, side, saturated)) = self.most_violated() else {
                return QpStatus::Optimal;
            };
            match self.add_constraint(c, side, saturated) {
                AddOutcome::Done => {}
                AddOutcome::Infeasible => return QpStatus::Infeasible,
                AddOutcome::IterationLimit => return QpStatus::IterationLimit,
            }
        }
    }

    /// Minimises the dual over the working multipliers (into `candidate`)
    /// and returns the first multiplier that leaves its range on the way
    /// there, with the step fraction, or `None` if the minimiser is allowed.
    fn blocking_in_subproblem(&mut self) -> Option<(usize, Exit, f64)> {
        let n = self.problem.n;
        let k = self.working_len;
        let mut largest: f64 = 1.0;
        for p in 0..k {
            let c = self.working[p] as usize;
            let side = match self.states[c] {
                ConstraintState::Working(side) => side,
                _ => Side::Upper,
            };
            let limit = self.problem.limit(c, side);
            self.candidate[p] = -(self.fixed_products[p] + limit);
        }
        ldl_solve(self.ldl, self.ldl_diag, n, k, self.candidate);
        for p in 0..k {
            largest = largest.max(self.candidate[p].abs());
        }
        let tolerance = DUAL_TOLERANCE * largest;
        let mut best: Option<(usize, Exit, f64)> = None;
        for p in 0..k {
            let c = self.working[p] as usize;
            let sign = match self.states[c] {
                ConstraintState::Working(side) => side.sign(),
                _ => 1.0,
            };
            let weight = self.problem.weight(c);
            let current = (sign * self.working_multipliers[p]).max(0.0);
            let target = sign * self.candidate[p];
            let blocking = if target < -tolerance {
                Some((Exit::ToZero, current / (current - target)))
            } else if weight > 0.0 && target > weight + tolerance {
                let current = current.min(weight);
                Some((Exit::ToSaturation, (weight - current) / (target - current)))
            } else {
                None
            };
            if let Some((exit, step)) = blocking
                && best.is_none_or(|(_, _, best_step)| step < best_step)
            {
                best = Some((p, exit, step));
            }
        }
        best
    }

    /// The constraint with the largest scaled violation above the tolerance:
    /// an inactive row or bound outside its limits, or a saturated soft row
    /// that is now strictly inside its violated limit. Returns it with the
    /// side and whether it was saturated.
    ///
    /// Constraints are checked lazily: each remembers its scaled slack at
    /// its last evaluation and the total movement of x (`drift`, in ‖·‖₂)
    /// at that time. A scaled value moves at most as far as x does, so a
    /// constraint whose old slack exceeds the movement since cannot be the
    /// most violated one and is skipped; in free space most rows are.
    fn most_violated(&mut self) -> Option<(usize, Side, bool)> {
        let (n, m) = (self.problem.n, self.problem.m);
        let drift = self.drift;
        let mut best = self.tolerance;
        let mut found = None;
        let rows = self.problem.rows;
        for c in 0..m + n {
            let state = self.states[c];
            if let ConstraintState::Working(_) = state {
                continue;
            }
            if drift - self.stamp[c] - self.slack[c] <= best {
                continue;
            }
            let (value, lower, upper, scale) = if c < m {
                let (first, end) = (self.row_first[c] as usize, self.row_end[c] as usize);
                let value = dot(&rows[c * n + first..c * n + end], &self.x[first..end]);
                (
                    value,
                    self.problem.row_lower[c],
                    self.problem.row_upper[c],
                    self.row_scale[c],
                )
            } else {
                let k = c - m;
                (
                    self.x[k],
                    self.problem.lower_bounds[k],
                    self.problem.upper_bounds[k],
                    1.0,
                )
            };
            let (excess, side, saturated) = match state {
                ConstraintState::Saturated(Side::Upper) => (upper - value, Side::Upper, true),
                ConstraintState::Saturated(Side::Lower) => (value - lower, Side::Lower, true),
                _ => {
                    let (above, below) = (value - upper, lower - value);
                    if above >= below {
                        (above, Side::Upper, false)
                    } else {
                        (below, Side::Lower, false)
                    }
                }
            };
            let excess = excess * scale;
            // NaN cannot occur (finite data, finite x), but must not stick as a slack.
            self.slack[c] = if excess.is_nan() {
                f64::NEG_INFINITY
            } else {
                -excess
            };
            self.stamp[c] = drift;
            if excess > best {
                best = excess;
                found = Some((c, side, saturated));
            }
        }
        found
    }

    /// Marks constraint c for evaluation at the next check (its state changed).
    fn forget_slack(&mut self, c: usize) {
        if let Some(slack) = self.slack.get_mut(c) {
            *slack = f64::NEG_INFINITY;
        }
    }

    /// The objective at x. A soft row that is inactive and whose slack at
    /// its last check exceeds how far x has moved since holds at x, so its
    /// violation is zero and its product is skipped: in free space most
    /// are, and the penalty's products were most of the objective's 3 % of
    /// a typical MPC solve's instructions. Needs `drift` current.
    fn objective(&self) -> f64 {
        let ranges = (&*self.row_first, &*self.row_end);
        self.problem.objective_on_ranges(self.x, Some(ranges), |c| {
            matches!(self.states[c], ConstraintState::Inactive)
                && self.drift - self.stamp[c] - self.slack[c] <= 0.0
        })
    }

    /// Adds the movement of x since the last call to `drift`.
    fn track_drift(&mut self) {
        let mut moved = 0.0;
        for (previous, current) in self.previous_x.iter_mut().zip(self.x.iter()) {
            let delta = current - *previous;
            moved += delta * delta;
            *previous = *current;
        }
        self.drift += libm::sqrt(moved);
    }

    /// Brings violated constraint c into the iteration. A newly violated
    /// constraint's multiplier grows from zero in the side's sign; a
    /// saturated soft row that became satisfied is released and its
    /// multiplier shrinks from ±ρ. If c is independent of the working set it
    /// is appended; otherwise dual ray steps (x unchanged) move multipliers
    /// until one blocks, which makes room, or prove infeasibility.
    fn add_constraint(&mut self, c: usize, side: Side, saturated: bool) -> AddOutcome {
        let sign = side.sign();
        let weight = self.problem.weight(c);
        // Direction in which the multiplier of c moves, in the side's sign.
        let growing = !saturated;
        let mut multiplier = if saturated { sign * weight } else { 0.0 };
        self.transform_into_entering(c);
        if saturated {
            // Its ±ρ a_c leaves the fixed part and is carried by `multiplier`.
            self.shift_fixed_by_entering(-multiplier);
            self.states[c] = ConstraintState::Inactive;
            self.multipliers[c] = 0.0;
        }
        loop {
            if self.try_append(c, side, multiplier) {
                return AddOutcome::Done;
            }
            if self.iterations >= self.max_iterations {
                self.park(c, side, multiplier);
                return AddOutcome::IterationLimit;
            }
            self.iterations += 1;
            // Dependent: direction p_W = −M_WW⁻¹ M_Wc · dλ_c with dλ_c = ±1.
            let n = self.problem.n;
            let k = self.working_len;
            let delta_c = if growing { sign } else { -sign };
            self.entering_products();
            self.direction[..k].copy_from_slice(&self.column[..k]);
            ldl_solve(self.ldl, self.ldl_diag, n, k, self.direction);
            let mut largest: f64 = 0.0;
            for p in 0..k {
                self.direction[p] *= -delta_c;
                largest = largest.max(self.direction[p].abs());
            }
            let negligible = 1e-14 * largest.max(1.0);
            // Blocking: None means the entering constraint itself.
            let mut best: Option<(Option<usize>, Exit, f64)> = None;
            let current_c = sign * multiplier;
            if growing && weight > 0.0 {
                best = Some((None, Exit::ToSaturation, (weight - current_c).max(0.0)));
            } else if !growing {
                best = Some((None, Exit::ToZero, current_c.max(0.0)));
            }
            for p in 0..k {
                let cp = self.working[p] as usize;
                let sign_p = match self.states[cp] {
                    ConstraintState::Working(side_p) => side_p.sign(),
                    _ => 1.0,
                };
                let weight_p = self.problem.weight(cp);
                let current = (sign_p * self.working_multipliers[p]).max(0.0);
                let rate = sign_p * self.direction[p];
                let blocking = if rate < -negligible {
                    Some((Exit::ToZero, current / -rate))
                } else if weight_p > 0.0 && rate > negligible {
                    Some((
                        Exit::ToSaturation,
                        (weight_p - current.min(weight_p)) / rate,
                    ))
                } else {
                    None
                };
                if let Some((exit, step)) = blocking
                    && best.is_none_or(|(_, _, best_step)| step < best_step)
                {
                    best = Some((Some(p), exit, step));
                }
            }
            let Some((blocker, exit, step)) = best else {
                self.park(c, side, multiplier);
                return AddOutcome::Infeasible;
            };
            for p in 0..k {
                self.working_multipliers[p] += step * self.direction[p];
            }
            multiplier += step * delta_c;
            match blocker {
                None => {
                    match exit {
                        Exit::ToSaturation => self.park(c, side, sign * weight),
                        Exit::ToZero => self.park(c, side, 0.0),
                    }
                    return AddOutcome::Done;
                }
                Some(p) => self.remove_working(p, exit),
            }
        }
    }

    /// Leaves constraint c outside the working set with the given multiplier
    /// (folded into the fixed part, so x stays consistent with it): saturated
    /// if it sits at ±ρ, else inactive.
    fn park(&mut self, c: usize, side: Side, multiplier: f64) {
        let weight = self.problem.weight(c);
        if multiplier != 0.0 {
            self.shift_fixed_by_entering(multiplier);
        }
        self.multipliers[c] = multiplier;
        self.forget_slack(c);
        self.states[c] = if weight > 0.0 && (side.sign() * multiplier) >= weight {
            ConstraintState::Saturated(side)
        } else {
            ConstraintState::Inactive
        };
    }

    /// `fixed += amount · entering`, keeping `fixed_products` in step.
    fn shift_fixed_by_entering(&mut self, amount: f64) {
        self.entering_products();
        for p in 0..self.working_len {
            self.fixed_products[p] += amount * self.column[p];
        }
        axpy(amount, self.entering, self.fixed);
    }

    /// Writes the working multipliers back per constraint and counts the
    /// nonzero ones.
    fn finish_multipliers(&mut self) -> usize {
        for p in 0..self.working_len {
            let c = self.working[p] as usize;
            self.multipliers[c] = self.working_multipliers[p];
        }
        self.multipliers.iter().filter(|v| **v != 0.0).count()
    }
}
