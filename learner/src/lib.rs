//! The learner side of MASTAVN: the learner daemon ([`daemon::run_learner`]:
//! rollouts in over iceoryx2, PPO or DAgger, weight versions out), the
//! single-process training it shares its update step with
//! ([`train::train_inline`]), validation while training ([`validate`]), the
//! learning curve ([`plot`]) and the memory-less probe of what one
//! observation tells ([`probe`]).

pub mod daemon;
pub mod plot;
pub mod probe;
pub mod train;
pub mod validate;
