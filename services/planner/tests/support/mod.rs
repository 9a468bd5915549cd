//! Shared test data of the planner's integration tests.

pub(crate) mod cells;
