//! The actor side of MASTAVN: [`shards::Shards`], a batch of environments
//! stepped in lock-step into flat buffers (or as independent groups, one per
//! thread); [`collect::Collector`], the actor loop that runs the policy over
//! them into a [`segment::Segment`]; and the
//! segment's rollout-sample form, which the actor daemon sends to the
//! learner and single-process training hands to PPO directly.

pub mod collect;
pub mod segment;
pub mod shards;
