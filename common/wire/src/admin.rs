//! Housekeeping of a machine's iceoryx2 resources: a process killed with
//! SIGKILL leaves its node and its share of services behind in `/dev/shm`;
//! the launcher removes such stale resources at start and checks that a
//! finished run left none of its own.

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeState};
use iceoryx2::prelude::*;

use crate::transport::{ipc, TransportError};

/// What a cleanup did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Dead nodes whose resources were removed.
    pub removed: u64,
    /// Dead nodes that could not be cleaned (permissions, or another
    /// process is cleaning them).
    pub failed: u64,
}

/// Removes the resources of every dead iceoryx2 node on this machine (of
/// any run: a dead node's resources are nobody's).
pub fn cleanup_dead_nodes() -> Result<Cleanup, TransportError> {
    let mut dead = 0u64;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if matches!(state, NodeState::Dead(_)) {
            dead += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(ipc("list nodes"))?;
    if dead == 0 {
        return Ok(Cleanup::default());
    }
    let node = NodeBuilder::new().create::<ipc::Service>().map_err(ipc("create node"))?;
    let state = node.try_cleanup_dead_nodes();
    Ok(Cleanup { removed: state.cleanups, failed: state.failed_cleanups })
}

/// Names of the iceoryx2 services of run `run_id` that exist now.
pub fn run_services(run_id: &str) -> Result<Vec<String>, TransportError> {
    let prefix = format!("mastavn/{run_id}/");
    let mut names = Vec::new();
    ipc::Service::list(Config::global_config(), |details| {
        let name = details.static_details.name().as_str();
        if name.starts_with(&prefix) {
            names.push(name.to_string());
        }
        CallbackProgression::Continue
    })
    .map_err(ipc("list services"))?;
    names.sort();
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RolloutDims, RolloutReceiver};

    /// A run's services are listed while a port holds them and gone once
    /// it is dropped; other runs' services are not listed.
    #[test]
    fn services_of_a_run_come_and_go() {
        let run = format!("admin-test-{}", std::process::id());
        assert_eq!(run_services(&run).unwrap(), Vec::<String>::new());
        let dims = RolloutDims { steps: 1, envs: 1, agents: 1, depth_len: 1, audio_len: 1, state_len: 1 };
        let receiver = RolloutReceiver::create(&run, dims, 1, 1).unwrap();
        let names = run_services(&run).unwrap();
        assert_eq!(names, vec![format!("mastavn/{run}/rollouts"), format!("mastavn/{run}/rollouts.ready")]);
        assert!(run_services(&format!("{run}x")).unwrap().is_empty());
        drop(receiver);
        assert!(run_services(&run).unwrap().is_empty());
        cleanup_dead_nodes().unwrap();
    }
}
