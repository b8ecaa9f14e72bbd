//! microgripd: the real-time control daemon of the piezo microgripper.
//!
//! Layers: [`rt`] and [`clock`] (platform), [`histogram`] (accounting), [`backend`] (I/O),
//! [`tick`] (one control period), [`control_loop`] (the periodic loop), [`spsc`] and
//! [`rt_link`] (the allocation-free link to the IPC thread), [`ipc`] (the iceoryx2 side).

pub mod backend;
pub mod clock;
pub mod control_loop;
pub mod histogram;
pub mod ipc;
pub mod rt;
pub mod rt_link;
pub mod spsc;
pub mod tick;
