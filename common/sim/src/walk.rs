//! Walking a straight line through the grid's cells (Amanatides and Woo's
//! traversal), for everything that follows a ray or a segment across a
//! scene: the depth renderer's rays and the acoustics' wall counts.
//!
//! A line is `origin + t · dir` (metres, map frame). The walk starts in the
//! cell holding `origin` and crosses one cell boundary per step, always the
//! nearest one ahead; a boundary is a vertical grid line (x = const, seen in
//! [`Scene::vwall`]) or a horizontal one ([`Scene::hwall`]).

use crate::scene::Scene;

/// The boundary a walk leaves its current cell by.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exit {
    /// The line parameter `t` at the boundary.
    pub t: f32,
    /// A vertical grid line (the walk moves along x); else horizontal.
    pub vertical: bool,
    /// The boundary line's index (`x` of a vertical line, `y` of a
    /// horizontal one).
    pub line: i64,
}

/// A walk through the cells a line crosses.
#[derive(Clone, Debug)]
pub struct CellWalk {
    cell: [i64; 2],
    step: [i64; 2],
    /// `t` at the next boundary along x and along y.
    t_max: [f32; 2],
    /// `t` between two boundaries along x and along y.
    dt: [f32; 2],
}

impl CellWalk {
    /// The walk along `origin + t · dir` on a grid of `grid` metres.
    pub fn new(grid: f32, origin: [f32; 2], dir: [f32; 2]) -> Self {
        let axis = |k: usize| {
            let cell = (origin[k] / grid).floor() as i64;
            let step: i64 = if dir[k] > 0.0 { 1 } else { -1 };
            let boundary = if step > 0 { (cell + 1) as f32 * grid } else { cell as f32 * grid };
            let (t_max, dt) = if dir[k] != 0.0 {
                ((boundary - origin[k]) / dir[k], grid / dir[k].abs())
            } else {
                (f32::INFINITY, f32::INFINITY)
            };
            (cell, step, t_max, dt)
        };
        let (x, y) = (axis(0), axis(1));
        CellWalk { cell: [x.0, y.0], step: [x.1, y.1], t_max: [x.2, y.2], dt: [x.3, y.3] }
    }

    /// The cell the walk is in (may lie outside the grid).
    pub fn cell(&self) -> [i64; 2] {
        self.cell
    }

    /// The boundary ahead: the nearer of the next vertical and horizontal
    /// lines (the vertical one on a tie).
    pub fn exit(&self) -> Exit {
        let vertical = self.t_max[0] <= self.t_max[1];
        let k = usize::from(!vertical);
        let line = if self.step[k] > 0 { self.cell[k] + 1 } else { self.cell[k] };
        Exit { t: self.t_max[k], vertical, line }
    }

    /// Whether the boundary ahead is a wall of `scene`; a boundary outside
    /// the grid counts as one.
    pub fn exit_is_wall(&self, scene: &Scene, exit: Exit) -> bool {
        let (w, h) = (i64::from(scene.width), i64::from(scene.height));
        let [cx, cy] = self.cell;
        if exit.vertical {
            !(0..h).contains(&cy) || !(0..=w).contains(&exit.line) || scene.vwall(exit.line as u32, cy as u32)
        } else {
            !(0..w).contains(&cx) || !(0..=h).contains(&exit.line) || scene.hwall(cx as u32, exit.line as u32)
        }
    }

    /// Crosses the boundary ahead into the next cell.
    pub fn advance(&mut self) {
        let k = usize::from(self.t_max[0] > self.t_max[1]);
        self.cell[k] += self.step[k];
        self.t_max[k] += self.dt[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_diagonal_walk_crosses_the_nearest_boundary_each_step() {
        // From (0.25, 0.1) along (1, 0.5) on a 1 m grid: x = 1 at t 0.75,
        // y = 1 at t 1.8, x = 2 at t 1.75, x = 3 at t 2.75.
        let mut walk = CellWalk::new(1.0, [0.25, 0.1], [1.0, 0.5]);
        let mut seen = Vec::new();
        for _ in 0..4 {
            let e = walk.exit();
            seen.push((walk.cell(), e.vertical, e.line, e.t));
            walk.advance();
        }
        assert_eq!(
            seen,
            vec![
                ([0, 0], true, 1, 0.75),
                ([1, 0], true, 2, 1.75),
                ([2, 0], false, 1, 1.8),
                ([2, 1], true, 3, 2.75),
            ]
        );
    }

    #[test]
    fn a_walk_backwards_and_along_an_axis() {
        let mut walk = CellWalk::new(0.5, [1.2, 0.7], [-1.0, 0.0]);
        let e = walk.exit();
        assert!(e.vertical && e.line == 2 && (e.t - 0.2).abs() < 1e-6, "{e:?}");
        walk.advance();
        assert_eq!(walk.cell(), [1, 1]);
        let e = walk.exit();
        assert!(e.vertical && e.line == 1 && (e.t - 0.7).abs() < 1e-6, "{e:?}");
    }

    #[test]
    fn boundaries_outside_the_grid_are_walls() {
        let scene = crate::fixtures::two_rooms();
        let walk = CellWalk::new(scene.grid, [0.5 * scene.grid, 0.5 * scene.grid], [-1.0, 0.0]);
        let e = walk.exit();
        assert_eq!((e.vertical, e.line), (true, 0));
        assert!(walk.exit_is_wall(&scene, e));
        let mut outside = walk.clone();
        outside.advance();
        assert_eq!(outside.cell(), [-1, 0]);
        assert!(outside.exit_is_wall(&scene, outside.exit()));
    }
}
