//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod circle;
pub mod files;
pub mod random_mlp;
pub mod reference;
pub mod signed;
