//! Scene geometry for sound propagation: walls crossed by a segment, the
//! door jambs sound bends around, and the shortest path through doors.
//!
//! - **jamb**: an end of a door opening, where the wall resumes; sound that
//!   has no line of sight diffracts around jambs. Each jamb is represented
//!   by two points 2 cm to either side of the wall line (just inside the
//!   gap), so a path can pass from one side to the other without crossing a
//!   wall.
//! - **diffraction path**: the shortest polyline from source to receiver
//!   through jamb points whose every leg has line of sight; consecutive
//!   points of one jamb are merged into one **corner** on the wall line.

use mastavn_sim::scene::{Axis, Scene};
use mastavn_sim::walk::CellWalk;

/// Offset of jamb points from the wall line and from the jamb, metres.
const JAMB_EPS: f32 = 0.02;

/// Number of walls the straight segment `p → q` (metres, map frame)
/// crosses, counting up to `limit`.
pub fn walls_crossed(scene: &Scene, p: [f32; 2], q: [f32; 2], limit: u32) -> u32 {
    let g = scene.grid;
    let target = [(q[0] / g).floor() as i64, (q[1] / g).floor() as i64];
    let mut walk = CellWalk::new(g, p, [q[0] - p[0], q[1] - p[1]]);
    let mut walls = 0;
    while walk.cell() != target && walls < limit {
        let exit = walk.exit();
        if exit.t > 1.0 {
            break;
        }
        walls += u32::from(walk.exit_is_wall(scene, exit));
        walk.advance();
    }
    walls
}

/// Euclidean distance in the plane.
pub fn plane_distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Jamb points of a scene and their mutual visibility, computed once per
/// scene.
pub struct Jambs {
    /// Jamb points (metres).
    pub points: Vec<[f32; 2]>,
    /// The corner (on the wall line) each point stands for.
    pub corner: Vec<[f32; 2]>,
    /// Index of the jamb each point belongs to (two points per jamb).
    pub jamb: Vec<u32>,
    /// Distance between every pair of points with line of sight, else ∞.
    pub visible: Vec<f32>,
}

impl Jambs {
    /// Finds every jamb of every opening.
    pub fn of(scene: &Scene) -> Jambs {
        let g = scene.grid;
        let (mut points, mut corner, mut jamb) = (Vec::new(), Vec::new(), Vec::new());
        for o in &scene.openings {
            let line = o.pos as f32 * g;
            for (along, inward) in [(o.from as f32 * g, JAMB_EPS), (o.to as f32 * g, -JAMB_EPS)] {
                // Each jamb adds two points, so this counts jambs so far.
                let id = (corner.len() / 2) as u32;
                let c = match o.axis {
                    Axis::Vertical => [line, along],
                    Axis::Horizontal => [along, line],
                };
                for side in [-JAMB_EPS, JAMB_EPS] {
                    let p = match o.axis {
                        Axis::Vertical => [line + side, along + inward],
                        Axis::Horizontal => [along + inward, line + side],
                    };
                    points.push(p);
                    corner.push(c);
                    jamb.push(id);
                }
            }
        }
        let n = points.len();
        let mut visible = vec![f32::INFINITY; n * n];
        for i in 0..n {
            visible[i * n + i] = 0.0;
            for j in i + 1..n {
                if walls_crossed(scene, points[i], points[j], 1) == 0 {
                    let d = plane_distance(points[i], points[j]);
                    visible[i * n + j] = d;
                    visible[j * n + i] = d;
                }
            }
        }
        Jambs { points, corner, jamb, visible }
    }

    /// The shortest path from `src` to `dst` through jamb points when there
    /// is no line of sight: the corners it bends around, in order (merged
    /// per jamb), or `None` if no such path exists.
    pub fn shortest_path(&self, scene: &Scene, src: [f32; 2], dst: [f32; 2]) -> Option<Vec<[f32; 2]>> {
        let n = self.points.len();
        if n == 0 {
            return None;
        }
        // Distance along a leg with line of sight, infinite through a wall.
        let leg = |a: [f32; 2], b: [f32; 2]| {
            if walls_crossed(scene, a, b, 1) == 0 {
                plane_distance(a, b)
            } else {
                f32::INFINITY
            }
        };
        let from_src: Vec<f32> = self.points.iter().map(|&p| leg(src, p)).collect();
        let to_dst: Vec<f32> = self.points.iter().map(|&p| leg(p, dst)).collect();
        // Dijkstra over the points, O(n²) on a dense graph.
        let mut best = from_src.clone();
        let mut prev = vec![usize::MAX; n];
        let mut done = vec![false; n];
        while let Some(u) =
            (0..n).filter(|&i| !done[i] && best[i].is_finite()).min_by(|&a, &b| best[a].total_cmp(&best[b]))
        {
            done[u] = true;
            for v in 0..n {
                let w = self.visible[u * n + v];
                if !done[v] && w.is_finite() && best[u] + w < best[v] {
                    best[v] = best[u] + w;
                    prev[v] = u;
                }
            }
        }
        let last = (0..n)
            .filter(|&i| best[i].is_finite() && to_dst[i].is_finite())
            .min_by(|&a, &b| (best[a] + to_dst[a]).total_cmp(&(best[b] + to_dst[b])))?;
        let mut chain = vec![last];
        while prev[*chain.last().expect("non-empty")] != usize::MAX {
            chain.push(prev[*chain.last().expect("non-empty")]);
        }
        chain.reverse();
        let mut corners: Vec<[f32; 2]> = Vec::new();
        let mut last_jamb = u32::MAX;
        for i in chain {
            if self.jamb[i] != last_jamb {
                corners.push(self.corner[i]);
                last_jamb = self.jamb[i];
            }
        }
        Some(corners)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 4×4 rooms (1 m grid) side by side, a 1-cell door at row 3 of
    /// the wall x = 4.
    fn two_rooms() -> Scene {
        mastavn_sim::fixtures::two_rooms_on(1.0, 4, 3)
    }

    #[test]
    fn walls_are_counted_along_segments() {
        let s = two_rooms();
        assert_eq!(walls_crossed(&s, [1.5, 1.5], [2.5, 0.5], 10), 0);
        // Through the middle wall: one wall.
        assert_eq!(walls_crossed(&s, [1.5, 1.5], [6.5, 1.5], 10), 1);
        // Through the door (row 3): no wall.
        assert_eq!(walls_crossed(&s, [3.5, 3.5], [4.5, 3.5], 10), 0);
        // Out of the building and back in: two walls.
        assert_eq!(walls_crossed(&s, [1.5, 0.5], [1.5, -0.5], 10), 1);
    }

    #[test]
    fn shortest_path_bends_around_the_door_jamb() {
        let s = two_rooms();
        let j = Jambs::of(&s);
        // One door: two jambs, a point on each side of the wall for each.
        assert_eq!(j.points.len(), 4);
        let path = j.shortest_path(&s, [1.5, 0.5], [6.5, 0.5]).unwrap();
        // The door spans y in [3, 4] on x = 4; the shortest way around goes
        // around its nearer jamb at (4, 3).
        assert_eq!(path, vec![[4.0, 3.0]]);
    }
}
