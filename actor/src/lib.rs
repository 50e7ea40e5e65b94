//! The actor side of MASTAVN. For now: [`shards::Shards`], a batch of
//! environments stepped in lock-step into flat buffers, which the actor
//! daemon and single-process training run their policy over.

pub mod collect;
pub mod shards;
