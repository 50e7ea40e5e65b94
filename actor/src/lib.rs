//! The actor side of MASTAVN: the actor daemon ([`daemon::run_actor`]), which
//! steps its environment shards with the newest weight version and sends
//! each rollout segment to the learner over iceoryx2. The shards, the actor
//! loop and the segment live in `mastavn-run`, shared with single-process
//! training and evaluation.

pub mod daemon;
