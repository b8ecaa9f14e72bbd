//! microgripd: the real-time control daemon of the piezo microgripper.
//!
//! Layers: [`rt`] and [`clock`] (platform), [`histogram`] (accounting), [`backend`] (I/O),
//! [`tick`] (one control period), [`control_loop`] (the periodic loop).

pub mod backend;
pub mod clock;
pub mod control_loop;
pub mod histogram;
pub mod rt;
pub mod tick;
