//! The `tuner` command-line program.
fn main() {}
