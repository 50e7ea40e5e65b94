//! Depth (and optional RGB) views rendered by ray casting the grid scene.
//!
//! The camera is a pinhole at `eye_height` above the node centre, looking
//! along the heading with zero pitch. For pixel `(c, r)` the unnormalised ray
//! is `d = f + x·right + y·up` with `x, y` the pixel centre on the image
//! plane at distance 1. A point `p = eye + u·d` then has planar (z-)depth
//! exactly `u`, as Habitat's depth sensor reports, so one 2-D traversal of
//! the grid per column serves every row: the horizontal ray `f + x·right`
//! crosses cells at parameters `u`, and row `y` is at height `eye + y·u`.
//! Walls are full height, furniture boxes have tops, floors are at 0 and
//! ceilings at the room's height. Depth is clipped at `max_depth` and
//! normalised to [0, 1].
//!
//! Views depend only on (node, heading), so a [`ViewCache`] keeps each one
//! after its first render, quantised to 16 bits (0.15 mm at 10 m).

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::nav::{Heading, Pose};
use crate::scene::Scene;
use crate::walk::CellWalk;

/// Camera intrinsics and placement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Image columns.
    pub width: u32,
    /// Image rows.
    pub height: u32,
    /// Horizontal field of view in degrees.
    pub hfov_deg: f32,
    /// Camera height above the floor in metres.
    pub eye_height: f32,
    /// Depth clip distance in metres (depth 1.0 in the image).
    pub max_depth: f32,
}

impl Default for Camera {
    fn default() -> Self {
        Camera { width: 64, height: 64, hfov_deg: 90.0, eye_height: 1.25, max_depth: 10.0 }
    }
}

impl Camera {
    /// Checks the image size.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.width == 0 || self.height == 0 || self.width > 1024 || self.height > 1024 {
            return Err(SimError::ImageSize { width: self.width, height: self.height });
        }
        Ok(())
    }

    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Surface {
    Floor(u16),
    Ceiling(u16),
    /// Wall of a room; `x_facing` when the wall's normal points east/west.
    Wall {
        room: u16,
        x_facing: bool,
    },
    FurnitureSide(u16),
    FurnitureTop(u16),
    Far,
}

#[derive(Clone, Copy, Debug)]
struct Segment {
    x: u32,
    y: u32,
    u0: f32,
    u1: f32,
    /// The segment ends on a wall facing east/west (`Some(true)`) or
    /// north/south (`Some(false)`).
    wall: Option<bool>,
}

/// Walks the grid from `origin` (metres) along `dir` (metres per unit `u`),
/// collecting cell segments until a wall or `u_max`.
fn traverse(scene: &Scene, origin: [f32; 2], dir: [f32; 2], u_max: f32, out: &mut Vec<Segment>) {
    out.clear();
    let mut walk = CellWalk::new(scene.grid, origin, dir);
    let mut u = 0.0f32;
    loop {
        let [cx, cy] = walk.cell();
        // The outside of the building is walled off, so the walk cannot
        // leave the grid; guard anyway against malformed scenes.
        if cx < 0 || cy < 0 || cx >= i64::from(scene.width) || cy >= i64::from(scene.height) {
            return;
        }
        let exit = walk.exit();
        let wall = walk.exit_is_wall(scene, exit);
        out.push(Segment {
            x: cx as u32,
            y: cy as u32,
            u0: u,
            u1: exit.t,
            wall: wall.then_some(exit.vertical),
        });
        if wall || exit.t > u_max {
            return;
        }
        u = exit.t;
        walk.advance();
    }
}

/// First surface along the pixel ray with vertical slope `y` (height gain
/// per unit `u`), given the column's segments.
fn shade_ray(scene: &Scene, eye: f32, y: f32, segs: &[Segment]) -> (f32, Surface) {
    for s in segs {
        let room = scene.room_at(s.x, s.y).unwrap_or(0);
        if let Some(idx) = scene.furniture_index(s.x, s.y) {
            let f = &scene.furniture[idx as usize];
            if eye + y * s.u0 <= f.height {
                return (s.u0, Surface::FurnitureSide(idx));
            }
            if y < 0.0 && eye + y * s.u1 < f.height {
                return ((f.height - eye) / y, Surface::FurnitureTop(idx));
            }
        }
        if y < 0.0 {
            let u_floor = eye / -y;
            if u_floor < s.u1 {
                return (u_floor.max(s.u0), Surface::Floor(room));
            }
        } else if y > 0.0 {
            let ceiling = scene.rooms.get(room as usize).map_or(3.0, |r| r.height);
            let u_ceil = (ceiling - eye) / y;
            if u_ceil < s.u1 {
                return (u_ceil.max(s.u0), Surface::Ceiling(room));
            }
        }
        if let Some(x_facing) = s.wall {
            return (s.u1, Surface::Wall { room, x_facing });
        }
    }
    (f32::INFINITY, Surface::Far)
}

fn colour(scene: &Scene, surface: Surface) -> [u8; 3] {
    let room = |r: u16| &scene.rooms[r as usize];
    let scale = |c: [u8; 3], k: f32| c.map(|v| (v as f32 * k).min(255.0) as u8);
    match surface {
        Surface::Floor(r) => room(r).floor.colour(),
        Surface::Ceiling(r) => scale(room(r).ceiling.colour(), 0.95),
        Surface::Wall { room: r, x_facing } => scale(room(r).wall.colour(), if x_facing { 0.8 } else { 1.0 }),
        Surface::FurnitureSide(i) => scale(scene.furniture[i as usize].colour, 0.75),
        Surface::FurnitureTop(i) => scene.furniture[i as usize].colour,
        Surface::Far => [0, 0, 0],
    }
}

/// Renders the view from `pose`: normalised depth (row-major, row 0 at the
/// top) into `depth`, and RGB into `rgb` when given.
pub fn render(scene: &Scene, camera: &Camera, pose: Pose, depth: &mut [f32], mut rgb: Option<&mut [u8]>) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    assert_eq!(depth.len(), w * h, "depth buffer size");
    let origin = scene.node_position(pose.node);
    let (fx, fy) = pose.heading.step();
    let (rx, ry) = pose.heading.right().step();
    let tan_h = (camera.hfov_deg.to_radians() * 0.5).tan();
    let tan_v = tan_h * h as f32 / w as f32;
    let mut segs = Vec::with_capacity(64);
    for c in 0..w {
        let xn = ((c as f32 + 0.5) / w as f32 * 2.0 - 1.0) * tan_h;
        let dir = [fx as f32 + xn * rx as f32, fy as f32 + xn * ry as f32];
        traverse(scene, origin, dir, camera.max_depth, &mut segs);
        for r in 0..h {
            let yn = (1.0 - (r as f32 + 0.5) / h as f32 * 2.0) * tan_v;
            let (u, surface) = shade_ray(scene, camera.eye_height, yn, &segs);
            let d = (u.min(camera.max_depth) / camera.max_depth).clamp(0.0, 1.0);
            depth[r * w + c] = d;
            if let Some(rgb) = rgb.as_deref_mut() {
                let fade = 1.0 - 0.5 * d;
                let px = colour(scene, surface).map(|v| (v as f32 * fade) as u8);
                rgb[(r * w + c) * 3..(r * w + c) * 3 + 3].copy_from_slice(&px);
            }
        }
    }
}

/// Rendered views of one scene, kept after their first use; shared by all
/// environments of a process.
pub struct ViewCache {
    camera: Camera,
    depth: Vec<OnceLock<Box<[u16]>>>,
    rgb: Vec<OnceLock<Box<[u8]>>>,
}

impl ViewCache {
    /// An empty cache for `scene` viewed through `camera`.
    pub fn new(scene: &Scene, camera: Camera) -> Self {
        let views = scene.num_nodes() * 4;
        ViewCache {
            camera,
            depth: (0..views).map(|_| OnceLock::new()).collect(),
            rgb: (0..views).map(|_| OnceLock::new()).collect(),
        }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    fn slot(pose: Pose) -> usize {
        pose.node as usize * 4 + pose.heading.index()
    }

    /// Writes the depth view from `pose` into `out` (rendering it once).
    pub fn depth_into(&self, scene: &Scene, pose: Pose, out: &mut [f32]) {
        let q = self.depth[Self::slot(pose)].get_or_init(|| {
            let mut d = vec![0.0; self.camera.pixels()];
            render(scene, &self.camera, pose, &mut d, None);
            d.iter().map(|&v| (v * 65535.0).round() as u16).collect()
        });
        for (o, &v) in out.iter_mut().zip(q.iter()) {
            *o = v as f32 * (1.0 / 65535.0);
        }
    }

    /// Writes the RGB view from `pose` into `out` (rendering it once).
    pub fn rgb_into(&self, scene: &Scene, pose: Pose, out: &mut [u8]) {
        let v = self.rgb[Self::slot(pose)].get_or_init(|| {
            let mut d = vec![0.0; self.camera.pixels()];
            let mut c = vec![0u8; self.camera.pixels() * 3];
            render(scene, &self.camera, pose, &mut d, Some(&mut c));
            c.into_boxed_slice()
        });
        out.copy_from_slice(v);
    }
}

/// Validates a (node, heading in degrees) pair against a scene.
pub fn pose_from_user(scene: &Scene, node: i64, heading_deg: i64) -> Result<Pose, SimError> {
    if node < 0 || node as usize >= scene.num_nodes() {
        return Err(SimError::NodeOutOfRange { scene: scene.name.clone(), node, count: scene.num_nodes() });
    }
    let heading = Heading::from_degrees(heading_deg).ok_or(SimError::BadHeading(heading_deg))?;
    Ok(Pose { node: node as u32, heading })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::box_room;
    use crate::set::SceneSet;

    fn view(scene: &Scene, cell: (u32, u32), heading: usize, camera: &Camera) -> Vec<f32> {
        let pose =
            Pose { node: scene.cell_node(cell.0, cell.1).unwrap(), heading: Heading::from_index(heading) };
        let mut d = vec![0.0; camera.pixels()];
        render(scene, camera, pose, &mut d, None);
        d
    }

    #[test]
    fn ray_hits_the_facing_wall_at_its_distance() {
        let s = box_room();
        let cam = Camera::default();
        // Cell (2,2) faces north: the wall line y = 0 is 2.5 cells = 1.25 m
        // away. Planar depth on a wall facing the camera is the same at every
        // pixel, and with HFOV 90° every row of the central columns reaches
        // the wall before floor or ceiling (|y| < 1 and the room is 2.5 m).
        let d = view(&s, (2, 2), 0, &cam);
        for r in 0..64 {
            for c in 16..48 {
                assert!((d[r * 64 + c] - 0.125).abs() < 1e-6, "row {r} col {c}: {}", d[r * 64 + c]);
            }
        }
    }

    #[test]
    fn floor_and_ceiling_at_their_distances() {
        let s = box_room();
        let cam = Camera { width: 64, height: 64, ..Camera::default() };
        // Facing east from (0,2): the east wall is 2.75 m away. The bottom
        // row looks down with slope y = -(1 - 1/64)·tan 45°, so it meets the
        // floor at u = 1.25 / |y|; the top row meets the 2.5 m ceiling at
        // u = (2.5 - 1.25) / y, the same distance.
        let d = view(&s, (0, 2), 3, &cam);
        let y = 1.0f32 - 1.0 / 64.0;
        let expect = 1.25 / y / 10.0;
        assert!((d[63 * 64 + 32] - expect).abs() < 1e-5, "{} vs {expect}", d[63 * 64 + 32]);
        assert!((d[32] - expect).abs() < 1e-5, "{} vs {expect}", d[32]);
        // The horizon row sees the wall.
        assert!((d[32 * 64 + 32] - 0.275).abs() < 1e-5);
    }

    #[test]
    fn depth_is_deterministic_and_cached_views_agree() {
        let set = SceneSet::Mp3dLike;
        let (a, b) = (set.generate(7), set.generate(7));
        let cam = Camera::default();
        let cache = ViewCache::new(&a, cam);
        let mut cached = vec![0.0; cam.pixels()];
        for node in (0..a.num_nodes() as u32).step_by(17) {
            for h in 0..4 {
                let va = view(&a, a.node_cell(node), h, &cam);
                let vb = view(&b, b.node_cell(node), h, &cam);
                assert!(va.iter().zip(&vb).all(|(x, y)| x.to_bits() == y.to_bits()));
                assert!(va.iter().all(|v| (0.0..=1.0).contains(v)));
                cache.depth_into(&a, Pose { node, heading: Heading::from_index(h) }, &mut cached);
                assert!(va.iter().zip(&cached).all(|(x, y)| (x - y).abs() <= 1.0 / 65535.0));
            }
        }
    }

    #[test]
    fn bad_poses_are_named() {
        let s = box_room();
        assert!(matches!(pose_from_user(&s, 24, 0), Err(SimError::NodeOutOfRange { count: 24, .. })));
        assert!(matches!(pose_from_user(&s, -1, 0), Err(SimError::NodeOutOfRange { .. })));
        assert!(matches!(pose_from_user(&s, 0, 45), Err(SimError::BadHeading(45))));
        assert_eq!(pose_from_user(&s, 3, 270).unwrap().heading, Heading::from_index(3));
    }
}
