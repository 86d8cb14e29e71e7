//! Gates: replay what a budget file lists and check every limit.
//!
//! Exit codes (a contract for CI): 0 every check held; 1 a check failed;
//! 2 the gate could not run (unreadable budget file, missing session or tool).

pub mod budgets;
pub mod checks;
pub mod junit;
pub mod run;

pub use budgets::{BudgetFile, Limits, RunSpec};
pub use checks::{evaluate, Check};
