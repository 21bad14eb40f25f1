//! `cape-plan`: plan and edit on scene files.
fn main() {}
