//! The wire contract between microgripd and every client, in any language.
//!
//! - [`vocab`]: the one vocabulary of the system (modes, fault codes, rejection reasons,
//!   real-time flags, command kinds). The daemon, the controllers, the wire records and the
//!   clients all use these definitions; nothing else defines a code.
//! - [`records`]: the `#[repr(C)]` records that travel through iceoryx2 shared memory. Every
//!   field is a fixed-width integer or an `f64`, padding is explicit, and size, alignment and
//!   every field offset are checked at compile time against the numbers written in the source.
//! - [`layout`]: the same layouts as data, from which `docs/wire.md` is generated (and a test
//!   compares the file with the code), so that another language can check its mirror.
//! - [`services`]: service names under `microgrip/<gripper>/` and the wire version that the
//!   daemon publishes as a service attribute.
//! - [`domain`]: where a gripper's iceoryx2 resources live and who may reach them.
//! - [`file`]: reading a configuration file a user names (regular files only, bounded).
//!
//! With the default `ipc` feature the records derive iceoryx2's `ZeroCopySend` with stable type
//! names and a domain builds its iceoryx2 configuration; without it the crate depends on libc
//! only. Without the `std` feature it is `no_std`: the vocabulary and the records, the parts
//! `microgrip-core` needs on a microcontroller.

// Without `std` the crate is the vocabulary and the records alone, for `microgrip-core`
// (which runs on a microcontroller too).
#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(feature = "std")]
pub mod domain;
#[cfg(feature = "ipc")]
pub mod domain_service;
#[cfg(feature = "std")]
pub mod file;
pub mod layout;
pub mod records;
#[cfg(feature = "std")]
pub mod sched;
#[cfg(feature = "std")]
pub mod services;
pub mod vocab;

pub use records::*;
#[cfg(feature = "std")]
pub use services::{WIRE_VERSION, WIRE_VERSION_KEY};
pub use vocab::*;
