//! shearsim: the std shell around `shearsim-core`: scene files, the run driver, MCAP traces.
//!
//! The binary (`src/main.rs`) is a thin clap front end over this library.

pub mod analyze;
pub mod bench;
pub mod checkpoint;
pub mod converge;
pub mod distributions;
pub mod driver;
pub mod engine;
pub mod golden;
pub mod inspect;
pub mod isa;
pub mod pairloop;
pub mod replay;
pub mod run;
pub mod scene;
pub mod stability;
pub mod svg;
pub mod sweep;
pub mod threads;
pub mod trace;
pub mod tracefile;
