//! Plots of an evaluation (see the module docs of `eval`).
