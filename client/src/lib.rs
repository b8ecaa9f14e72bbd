//! Client of microgripd: wire types, iceoryx2 services and the thin API (plus the gripctl CLI).
//!
//! Empty for now: issue #3 fills it. Nothing here is used yet.
