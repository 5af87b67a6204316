#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
//! pucl-core: the no_std runtime of learned constraint models.

pub mod robot;
