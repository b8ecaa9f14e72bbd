//! microgripd: the real-time control daemon of the piezo microgripper.
//!
//! Layers: [`rt`] and [`clock`] (platform), [`histogram`] and [`stats`] (accounting),
//! [`backend`] (I/O: the simulated plant, Comedi cards), [`tick`] (one control period),
//! [`control_loop`] and [`lifecycle`] (the periodic loop), [`spsc`] and [`rt_link`] (the
//! allocation-free link to the IPC thread), [`ipc`] (the iceoryx2 side), [`notify`] (systemd's notify protocol), [`fault_signals`] (a
//! damaged shared segment ends in a ramp). `docs/ARCHITECTURE.md`
//! follows one sample and one command through them.

pub mod backend;
pub mod clock;
pub mod control_loop;
pub mod fault_signals;
pub mod histogram;
pub mod ipc;
pub mod lifecycle;
pub mod notify;
pub mod rt;
pub mod rt_link;
pub mod spsc;
pub mod stats;
pub mod tick;
pub mod unit;
