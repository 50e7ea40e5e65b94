//! Poses, actions and distances on the navigation graph.
//!
//! - **heading**: one of four directions, as degrees counter-clockwise from
//!   north seen from above: 0° north (row − 1), 90° west, 180° south, 270° east.
//!   TURN_LEFT adds 90°, TURN_RIGHT subtracts 90°.
//! - **pose**: a grid node plus a heading.
//! - **geodesic distance**: fewest MOVE_FORWARD steps between two nodes on the
//!   navigation graph ("grid steps"; multiply by the grid size for metres).
//! - **goal field**: for one target node, the geodesic distance of every node
//!   and, for every pose, the fewest turns along any shortest path to the
//!   target. It gives the reward shaping, the oracle's actions and the n* of
//!   SNA.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::scene::{Scene, NO_NODE};

/// One of the four headings; see the module docs for the convention.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "u32", into = "u32")]
pub struct Heading(u8);

impl Heading {
    /// North, west, south, east, in index order.
    pub const ALL: [Heading; 4] = [Heading(0), Heading(1), Heading(2), Heading(3)];

    /// From an index 0..4 (degrees / 90).
    pub fn from_index(i: usize) -> Heading {
        Heading((i % 4) as u8)
    }

    /// From degrees; `None` unless a multiple of 90 (any sign).
    pub fn from_degrees(deg: i64) -> Option<Heading> {
        (deg % 90 == 0).then(|| Heading((deg / 90).rem_euclid(4) as u8))
    }

    /// Index 0..4.
    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// Degrees counter-clockwise from north.
    pub fn degrees(self) -> u32 {
        self.0 as u32 * 90
    }

    /// The heading after TURN_LEFT.
    pub fn left(self) -> Heading {
        Heading((self.0 + 1) % 4)
    }

    /// The heading after TURN_RIGHT.
    pub fn right(self) -> Heading {
        Heading((self.0 + 3) % 4)
    }

    /// Cell offset `(dx, dy)` of one step forward.
    pub fn step(self) -> (i32, i32) {
        match self.0 {
            0 => (0, -1),
            1 => (-1, 0),
            2 => (0, 1),
            _ => (1, 0),
        }
    }

    /// Fewest 90° turns from `self` to `other` (0, 1 or 2).
    pub fn turns_to(self, other: Heading) -> u32 {
        let d = (other.0 + 4 - self.0) % 4;
        if d == 3 {
            1
        } else {
            d as u32
        }
    }
}

impl TryFrom<u32> for Heading {
    type Error = String;
    fn try_from(deg: u32) -> Result<Self, String> {
        Heading::from_degrees(deg as i64)
            .filter(|_| deg < 360)
            .ok_or_else(|| format!("heading {deg} is not one of 0, 90, 180, 270"))
    }
}

impl From<Heading> for u32 {
    fn from(h: Heading) -> u32 {
        h.degrees()
    }
}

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
    pub const ALL: [Action; 4] = [
        Action::Stop,
        Action::MoveForward,
        Action::TurnLeft,
        Action::TurnRight,
    ];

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
        assert!(
            (target as usize) < n,
            "target {target} out of range ({n} nodes)"
        );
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
            && self.turns(Pose {
                node: ahead,
                heading: pose.heading,
            }) == here
        {
            return Action::MoveForward;
        }
        // Turning left or right leaves one turn fewer on one of the sides
        // (when the way out is behind, on both).
        let left = self.turns(Pose {
            node: pose.node,
            heading: pose.heading.left(),
        });
        if left + 1 == here {
            Action::TurnLeft
        } else {
            Action::TurnRight
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_turn_and_step_consistently() {
        for h in Heading::ALL {
            assert_eq!(h.left().right(), h);
            assert_eq!(h.left().left().left().left(), h);
            let (dx, dy) = h.step();
            let (lx, ly) = h.left().step();
            // Seen from above with y pointing south, turning left rotates
            // the step vector (dx, dy) to (dy, -dx).
            assert_eq!((lx, ly), (dy, -dx));
            assert_eq!(h.turns_to(h.left()), 1);
            assert_eq!(h.turns_to(h.right()), 1);
            assert_eq!(h.turns_to(h.left().left()), 2);
        }
        assert_eq!(Heading::from_degrees(-90), Some(Heading::from_index(3)));
        assert_eq!(Heading::from_degrees(45), None);
        assert_eq!(Heading::from_index(1).step(), (-1, 0));
    }
}
