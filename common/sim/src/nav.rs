//! Poses, actions and distances on the navigation graph.
//!
//! - **heading**: one of four directions ([`Heading`], in [`crate::heading`]).
//! - **pose**: a grid node plus a heading.
//! - **geodesic distance**: fewest MOVE_FORWARD steps between two nodes on the
//!   navigation graph ("grid steps"; multiply by the grid size for metres).
//! - **goal field**: for one target node, the geodesic distance of every node
//!   and, for every pose, the fewest turns along any shortest path to the
//!   target. It gives the reward shaping, the oracle's actions and the n* of
//!   SNA.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

pub use crate::heading::Heading;
use crate::scene::{Scene, NO_NODE};

/// An agent's action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
#[repr(u8)]
pub enum Action {
    /// Declare the target reached.
    Stop = 0,
    /// One grid step in the heading (blocked: stay, a collision).
    MoveForward = 1,
    /// Rotate 90° counter-clockwise.
    TurnLeft = 2,
    /// Rotate 90° clockwise.
    TurnRight = 3,
}

impl Action {
    /// All actions in index order (the policy's logit order).
    pub const ALL: [Action; 4] = [Action::Stop, Action::MoveForward, Action::TurnLeft, Action::TurnRight];

    /// The action with this logit index (mod 4).
    pub fn from_index(i: usize) -> Action {
        Action::ALL[i % 4]
    }
}

/// A grid node and a heading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Pose {
    /// Grid node.
    pub node: u32,
    /// Heading.
    pub heading: Heading,
}

/// Distances to one target node; see the module docs.
#[derive(Clone, Debug, Default)]
pub struct GoalField {
    target: u32,
    dist: Vec<u16>,
    /// Fewest turns along a shortest path, per pose `node * 4 + heading`.
    turns: Vec<u16>,
    queue: VecDeque<u32>,
}

/// Distance of nodes the target cannot reach (never happens inside one
/// scene, whose graph is connected).
pub const UNREACHABLE: u16 = u16::MAX;

impl GoalField {
    /// Recomputes the field for `target`, reusing the buffers.
    pub fn compute(&mut self, scene: &Scene, target: u32) {
        let n = scene.num_nodes();
        assert!((target as usize) < n, "target {target} out of range ({n} nodes)");
        self.target = target;
        self.dist.clear();
        self.dist.resize(n, UNREACHABLE);
        self.turns.clear();
        self.turns.resize(4 * n, u16::MAX);
        self.queue.clear();

        // Breadth-first from the target: nodes leave the queue in order of
        // non-decreasing distance, so when a node is processed every node
        // one step closer is final.
        self.dist[target as usize] = 0;
        self.queue.push_back(target);
        while let Some(v) = self.queue.pop_front() {
            let dv = self.dist[v as usize];
            // Turns-to-go at v: leaving in heading h' costs the turns of the
            // node one step closer; turning first costs 1 per 90°.
            let mut leave = [u16::MAX; 4];
            if v == target {
                leave = [0; 4];
            } else {
                for h in Heading::ALL {
                    let u = scene.neighbour(v, h);
                    if u != NO_NODE && self.dist[u as usize] == dv - 1 {
                        leave[h.index()] = self.turns[u as usize * 4 + h.index()];
                    }
                }
            }
            for h in Heading::ALL {
                let best = Heading::ALL
                    .iter()
                    .filter(|h2| leave[h2.index()] != u16::MAX)
                    .map(|&h2| leave[h2.index()] + h.turns_to(h2) as u16)
                    .min()
                    .expect("a node with a finite distance has a way out");
                self.turns[v as usize * 4 + h.index()] = best;
            }
            for &u in scene.neighbours(v) {
                if u != NO_NODE && self.dist[u as usize] == UNREACHABLE {
                    self.dist[u as usize] = dv + 1;
                    self.queue.push_back(u);
                }
            }
        }
    }

    /// The target node this field was computed for.
    pub fn target(&self) -> u32 {
        self.target
    }

    /// Geodesic distance of `node` to the target in grid steps.
    pub fn distance(&self, node: u32) -> u16 {
        self.dist[node as usize]
    }

    /// All node distances.
    pub fn distances(&self) -> &[u16] {
        &self.dist
    }

    /// Fewest turns along a shortest path from `pose`.
    pub fn turns(&self, pose: Pose) -> u16 {
        self.turns[pose.node as usize * 4 + pose.heading.index()]
    }

    /// n*: the fewest actions from `pose` along a shortest path, the turns
    /// and the final STOP included.
    pub fn optimal_actions(&self, pose: Pose) -> u32 {
        self.distance(pose.node) as u32 + self.turns(pose) as u32 + 1
    }

    /// The first action of a shortest path with the fewest turns: STOP on
    /// the target, forward when the heading already leads along such a
    /// path, otherwise the turn towards the best way out (left on a tie).
    pub fn best_action(&self, scene: &Scene, pose: Pose) -> Action {
        if pose.node == self.target {
            return Action::Stop;
        }
        let here = self.turns(pose);
        let ahead = scene.neighbour(pose.node, pose.heading);
        if ahead != NO_NODE
            && self.distance(ahead) + 1 == self.distance(pose.node)
            && self.turns(Pose { node: ahead, heading: pose.heading }) == here
        {
            return Action::MoveForward;
        }
        // Turning left or right leaves one turn fewer on one of the sides
        // (when the way out is behind, on both).
        let left = self.turns(Pose { node: pose.node, heading: pose.heading.left() });
        if left + 1 == here {
            Action::TurnLeft
        } else {
            Action::TurnRight
        }
    }
}

#[cfg(test)]
mod graph_tests {
    use std::cmp::Reverse;
    use std::collections::{BinaryHeap, VecDeque};

    use proptest::prelude::*;

    use super::*;
    use crate::fixtures::two_rooms;
    use crate::set::SceneSet;

    /// Reference BFS over cells using only `walkable` and `wall_between`.
    fn bfs_cells(scene: &Scene, target: u32) -> Vec<u16> {
        let (w, h) = (scene.width, scene.height);
        let mut dist = vec![UNREACHABLE; (w * h) as usize];
        let (tx, ty) = scene.node_cell(target);
        dist[(ty * w + tx) as usize] = 0;
        let mut q = VecDeque::from([(tx, ty)]);
        while let Some((x, y)) = q.pop_front() {
            let d = dist[(y * w + x) as usize];
            let cand = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)];
            for (nx, ny) in cand {
                if nx < w && ny < h && scene.walkable(nx, ny) && !scene.wall_between(x, y, nx, ny) {
                    let i = (ny * w + nx) as usize;
                    if dist[i] == UNREACHABLE {
                        dist[i] = d + 1;
                        q.push_back((nx, ny));
                    }
                }
            }
        }
        (0..scene.num_nodes() as u32)
            .map(|v| {
                let (x, y) = scene.node_cell(v);
                dist[(y * w + x) as usize]
            })
            .collect()
    }

    /// Reference: Dijkstra over poses with lexicographic cost (moves, turns)
    /// to reach the target in any heading.
    fn brute_force_actions(scene: &Scene, target: u32, start: Pose) -> u32 {
        let key = |p: Pose| p.node as usize * 4 + p.heading.index();
        let mut best = vec![(u32::MAX, u32::MAX); scene.num_nodes() * 4];
        let mut heap = BinaryHeap::new();
        best[key(start)] = (0, 0);
        heap.push(Reverse(((0u32, 0u32), start.node, start.heading.index())));
        while let Some(Reverse(((m, t), node, h))) = heap.pop() {
            let pose = Pose { node, heading: Heading::from_index(h) };
            if (m, t) > best[key(pose)] {
                continue;
            }
            if node == target {
                return m + t + 1;
            }
            let mut relax = |p: Pose, c: (u32, u32)| {
                if c < best[key(p)] {
                    best[key(p)] = c;
                    heap.push(Reverse((c, p.node, p.heading.index())));
                }
            };
            relax(Pose { node, heading: pose.heading.left() }, (m, t + 1));
            relax(Pose { node, heading: pose.heading.right() }, (m, t + 1));
            let ahead = scene.neighbour(node, pose.heading);
            if ahead != NO_NODE {
                relax(Pose { node: ahead, heading: pose.heading }, (m + 1, t));
            }
        }
        unreachable!("connected scene")
    }

    #[test]
    fn geodesic_goes_through_the_door() {
        let s = two_rooms();
        let a = s.cell_node(0, 0).unwrap();
        let b = s.cell_node(7, 0).unwrap();
        let mut f = GoalField::default();
        f.compute(&s, b);
        // (0,0) → (3,2) is 3 + 2 = 5 steps, through the door to (4,2) is 1,
        // then (4,2) → (7,0) is 3 + 2 = 5: 11 in all, against a Manhattan
        // distance of 7 if the wall were not there.
        assert_eq!(f.distance(a), 11);
        // Facing north at (0,0): turn right to face east... the fewest
        // actions: 11 moves, the turns of a best path, and STOP.
        let p = Pose { node: a, heading: Heading::from_index(0) };
        assert_eq!(f.optimal_actions(p), brute_force_actions(&s, b, p));
    }

    /// The teacher (DAgger's labels) from every pose of a scene: following
    /// `best_action` reaches the target and stops there after exactly
    /// `optimal_actions` actions.
    #[test]
    fn the_teacher_from_every_pose_reaches_the_target_in_the_oracle_count() {
        let scene = SceneSet::ReplicaLike.generate(0);
        let n = scene.num_nodes() as u32;
        let mut f = GoalField::default();
        f.compute(&scene, n / 2);
        let mut poses = 0;
        for node in (0..n).filter(|&v| f.distance(v) != UNREACHABLE) {
            for h in Heading::ALL {
                let start = Pose { node, heading: h };
                let (mut pose, mut taken) = (start, 0);
                loop {
                    taken += 1;
                    assert!(taken <= f.optimal_actions(start), "{start:?}: more actions than the oracle's");
                    match f.best_action(&scene, pose) {
                        Action::Stop => break,
                        Action::MoveForward => pose.node = scene.neighbour(pose.node, pose.heading),
                        Action::TurnLeft => pose.heading = pose.heading.left(),
                        Action::TurnRight => pose.heading = pose.heading.right(),
                    }
                }
                assert_eq!((pose.node, taken), (f.target(), f.optimal_actions(start)), "{start:?}");
                poses += 1;
            }
        }
        assert!(poses > 400, "{poses} poses");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn goal_field_matches_reference_searches(
            mp3d in any::<bool>(),
            scene_pick in 0usize..1000,
            target_pick in 0usize..10_000,
            start_pick in 0usize..10_000,
            heading in 0usize..4,
        ) {
            let set = if mp3d { SceneSet::Mp3dLike } else { SceneSet::ReplicaLike };
            let scene = set.generate(scene_pick % set.len());
            let n = scene.num_nodes();
            let target = (target_pick % n) as u32;
            let mut f = GoalField::default();
            f.compute(&scene, target);
            prop_assert_eq!(f.distances(), &bfs_cells(&scene, target)[..]);
            let start = Pose { node: (start_pick % n) as u32, heading: Heading::from_index(heading) };
            prop_assert_eq!(f.optimal_actions(start), brute_force_actions(&scene, target, start));
            // Following best_action realises exactly n* actions.
            let mut pose = start;
            let mut taken = 0;
            loop {
                taken += 1;
                match f.best_action(&scene, pose) {
                    Action::Stop => break,
                    Action::MoveForward => {
                        let next = scene.neighbour(pose.node, pose.heading);
                        prop_assert!(next != NO_NODE);
                        pose.node = next;
                    }
                    Action::TurnLeft => pose.heading = pose.heading.left(),
                    Action::TurnRight => pose.heading = pose.heading.right(),
                }
                prop_assert!(taken <= f.optimal_actions(start));
            }
            prop_assert_eq!(pose.node, target);
            prop_assert_eq!(taken, f.optimal_actions(start));
        }
    }
}
