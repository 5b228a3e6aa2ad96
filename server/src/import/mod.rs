//! Importers from public recording formats into the Tofu trace format.

pub mod ilc;
pub mod oxford;
pub mod rtt_haiyaoyu;
