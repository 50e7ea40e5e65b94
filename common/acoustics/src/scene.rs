//! Propagation in a grid scene: direct, diffracted, transmitted and
//! reflected paths plus the late tail, between two grid nodes.

use mastavn_sim::scene::Scene;

use crate::bands::{BandGains, MAX_BANDS};
use crate::geometry::{plane_distance, walls_crossed, Jambs};
use crate::paths::{
    add_images, air, corner_loss, direct, tail, ImageRoom, Path, PathKind, Propagation, DOOR_AREA, WALL_TL_DB,
};
use crate::room::{
    absorption, extend, furniture_absorption, lined, opening_absorption, reflection, Absorbers, RoomAcoustics,
};
use crate::{RirConfig, SPEED_OF_SOUND};
use mastavn_sim::material::Material;
use mastavn_sim::scene::Axis;

/// Height of a doorway's opening, metres (capped by the lower room's ceiling).
pub const DOOR_HEIGHT: f32 = 2.1;

/// Per-scene acoustic precomputation: room acoustics and door jambs.
pub struct SceneAcoustics {
    /// Acoustics of each room.
    pub rooms: Vec<RoomAcoustics>,
    /// Image-source boxes of each room.
    pub boxes: Vec<ImageRoom>,
    /// Door jambs and their visibility.
    pub jambs: Jambs,
}

impl SceneAcoustics {
    /// Analyses `scene`: each room's surfaces (walls with their curtains,
    /// floor with its rugs, ceiling), what stands in it (furniture boxes by
    /// kind, loose textiles) and its doorways.
    pub fn new(scene: &Scene) -> SceneAcoustics {
        let g = scene.grid;
        let mut objects = vec![[0.0f32; MAX_BANDS]; scene.rooms.len()];
        let mut furniture_volume = vec![0.0f32; scene.rooms.len()];
        for f in &scene.furniture {
            let Some(r) = scene.room_at(f.rect.x0, f.rect.y0) else { continue };
            let size = [f.rect.w() as f32 * g, f.rect.h() as f32 * g, f.height];
            let a = furniture_absorption(f.kind, size);
            for (o, v) in objects[r as usize].iter_mut().zip(a) {
                *o += v;
            }
            furniture_volume[r as usize] += size[0] * size[1] * size[2];
        }
        // Each room's surfaces (curtains and rugs lining them) and contents.
        let mut surfaces = Vec::new();
        let mut own = Vec::new();
        for (i, r) in scene.rooms.iter().enumerate() {
            let size = [r.rect.w() as f32 * g, r.rect.h() as f32 * g, r.height];
            let soft = scene.furnishings[i];
            let wall_area = 2.0 * (size[0] + size[1]) * size[2];
            let floor_area = size[0] * size[1];
            let wall = lined(extend(r.wall.wall_absorption()), wall_area, Material::Curtain, soft.curtain_m2);
            let floor = lined(absorption(r.floor), floor_area, Material::Rug, soft.rug_m2);
            let ceiling = absorption(r.ceiling);
            let textile = absorption(Material::Textile);
            for (o, t) in objects[i].iter_mut().zip(textile) {
                *o += soft.textile_m2 * t;
            }
            let sabine: BandGains = std::array::from_fn(|b| {
                wall_area * wall[b] + floor_area * (floor[b] + ceiling[b]) + objects[i][b]
            });
            surfaces.push((size, wall, floor, ceiling));
            own.push(sabine);
        }
        // Doorways, each absorbing for the rooms on both sides of it.
        let mut openings = vec![[0.0f32; MAX_BANDS]; scene.rooms.len()];
        for o in &scene.openings {
            // The cells on either side of the opening's first cell (none past
            // the scene's edge: an opening there leads outside).
            let room = |x: Option<u32>, y: Option<u32>| match (x, y) {
                (Some(x), Some(y)) if x < scene.width && y < scene.height => scene.room_at(x, y),
                _ => None,
            };
            let (a, b) = match o.axis {
                Axis::Vertical => (room(o.pos.checked_sub(1), Some(o.from)), room(Some(o.pos), Some(o.from))),
                Axis::Horizontal => {
                    (room(Some(o.from), o.pos.checked_sub(1)), room(Some(o.from), Some(o.pos)))
                }
            };
            let (Some(a), Some(b)) = (a, b) else { continue };
            let (a, b) = (a as usize, b as usize);
            let height = DOOR_HEIGHT.min(scene.rooms[a].height).min(scene.rooms[b].height);
            let area = (o.to - o.from) as f32 * g * height;
            for (here, there) in [(a, b), (b, a)] {
                let d = opening_absorption(area, &own[there]);
                for (x, v) in openings[here].iter_mut().zip(d) {
                    *x += v;
                }
            }
        }
        let mut rooms = Vec::new();
        let mut boxes = Vec::new();
        for (i, r) in scene.rooms.iter().enumerate() {
            let (size, wall, floor, ceiling) = surfaces[i];
            let absorbers =
                Absorbers { objects: objects[i], openings: openings[i], volume: furniture_volume[i] };
            rooms.push(RoomAcoustics::furnished(size, wall, floor, ceiling, &absorbers));
            boxes.push(ImageRoom {
                min: [r.rect.x0 as f32 * g, r.rect.y0 as f32 * g],
                max: [r.rect.x1 as f32 * g, r.rect.y1 as f32 * g],
                height: r.height,
                walls: reflection(&wall),
                floor: reflection(&floor),
                ceiling: reflection(&ceiling),
            });
        }
        SceneAcoustics { rooms, boxes, jambs: Jambs::of(scene) }
    }
}

fn room_of(scene: &Scene, p: [f32; 2]) -> Option<usize> {
    let (x, y) = ((p[0] / scene.grid).floor(), (p[1] / scene.grid).floor());
    if x < 0.0 || y < 0.0 || x >= scene.width as f32 || y >= scene.height as f32 {
        return None;
    }
    scene.room_at(x as u32, y as u32).map(usize::from)
}

/// Where the segment `from → to` (with `to` inside `b`) enters box `b`,
/// nudged 1 cm inside; `from` itself if it is inside.
fn entry_point(b: &ImageRoom, from: [f32; 2], to: [f32; 2]) -> [f32; 2] {
    let inside = |p: [f32; 2]| p[0] >= b.min[0] && p[0] <= b.max[0] && p[1] >= b.min[1] && p[1] <= b.max[1];
    if inside(from) {
        return from;
    }
    // Liang–Barsky clip of the parameter range to the box.
    let d = [to[0] - from[0], to[1] - from[1]];
    let mut t0 = 0.0f32;
    for axis in 0..2 {
        if d[axis].abs() > 1e-9 {
            let (a, c) = ((b.min[axis] - from[axis]) / d[axis], (b.max[axis] - from[axis]) / d[axis]);
            t0 = t0.max(a.min(c));
        }
    }
    let len = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
    let t = (t0 + 0.01 / len).min(1.0);
    [from[0] + t * d[0], from[1] + t * d[1]]
}

/// All paths from a source at `source` to a listener at `listener`
/// (metres, map frame, at the configured heights).
pub fn propagate(
    scene: &Scene,
    sa: &SceneAcoustics,
    source: [f32; 2],
    listener: [f32; 2],
    cfg: &RirConfig,
) -> Propagation {
    let s3 = [source[0], source[1], cfg.source_height];
    let l3 = [listener[0], listener[1], cfg.ear_height];
    let mut prop = Propagation::default();
    let Some(room) = room_of(scene, listener) else {
        return prop;
    };
    let bx = &sa.boxes[room];
    let walls = walls_crossed(scene, source, listener, 8);
    // The last leg into the listener's room: (start point, amplitude lost
    // before it, length travelled before it).
    let (apparent, base, offset, origin) = if walls == 0 {
        let d = direct(s3, l3);
        let origin = d.delay;
        prop.paths.push(d);
        let entry = entry_point(bx, source, listener);
        (entry, [1.0; MAX_BANDS], plane_distance(source, entry), origin)
    } else {
        if cfg.transmission {
            let mut t = direct(s3, l3);
            t.kind = PathKind::Transmitted { walls };
            for (g, tl) in t.gains.iter_mut().zip(WALL_TL_DB) {
                *g *= 10f32.powf(-tl * walls as f32 / 20.0);
            }
            prop.paths.push(t);
        }
        let Some(corners) = sa.jambs.shortest_path(scene, source, listener) else {
            return prop;
        };
        let mut points = vec![source];
        points.extend(&corners);
        points.push(listener);
        let mut loss = [1.0f32; MAX_BANDS];
        for w in points.windows(3) {
            let detour = plane_distance(w[0], w[1]) + plane_distance(w[1], w[2]) - plane_distance(w[0], w[2]);
            let c = corner_loss(detour);
            for b in 0..MAX_BANDS {
                loss[b] *= c[b];
            }
        }
        let last = points[points.len() - 2];
        let before: f32 = points[..points.len() - 1].windows(2).map(|w| plane_distance(w[0], w[1])).sum();
        let leg = [last[0] - listener[0], last[1] - listener[1], cfg.source_height - cfg.ear_height];
        let total = before + (leg[0] * leg[0] + leg[1] * leg[1] + leg[2] * leg[2]).sqrt();
        let a = air(total);
        let n = (leg[0] * leg[0] + leg[1] * leg[1] + leg[2] * leg[2]).sqrt().max(1e-9);
        prop.paths.push(Path {
            kind: PathKind::Diffracted { corners: corners.len() as u32 },
            delay: total / SPEED_OF_SOUND,
            gains: std::array::from_fn(|b| loss[b] * a[b] / total.max(0.1)),
            dir: [leg[0] / n, leg[1] / n, leg[2] / n],
        });
        let entry = entry_point(bx, last, listener);
        (entry, loss, before + plane_distance(last, entry), total / SPEED_OF_SOUND)
    };
    let src3 = [apparent[0], apparent[1], cfg.source_height];
    if cfg.max_order > 0 {
        add_images(&mut prop.paths, bx, src3, l3, cfg.max_order, &base, offset);
    }
    if cfg.tail {
        // Power entering the room: all of it from inside, else what a door
        // lets through at the entry distance, times the corner losses.
        let coupling: BandGains = if offset < 0.02 {
            [1.0; MAX_BANDS]
        } else {
            let k = (DOOR_AREA / (4.0 * std::f32::consts::PI * offset * offset)).min(1.0);
            base.map(|g| k * g * g)
        };
        let seed = (room as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ scene.width as u64;
        prop.tail = Some(tail(&sa.rooms[room], origin, &coupling, cfg.max_order, seed));
    }
    prop
}

/// Paths in a closed box of `size` metres with one absorption for every
/// surface and band, holding furniture of `objects_m2` m² absorption area in
/// every band (the `--shoebox` mode, for validation; the furniture absorbs
/// in the late tail, its boxes reflect nothing).
pub fn propagate_shoebox(
    size: [f32; 3],
    alpha: f32,
    objects_m2: f32,
    source: [f32; 3],
    listener: [f32; 3],
    cfg: &RirConfig,
) -> Propagation {
    let a = [alpha; MAX_BANDS];
    let beta = reflection(&a);
    let bx = ImageRoom {
        min: [0.0, 0.0],
        max: [size[0], size[1]],
        height: size[2],
        walls: beta,
        floor: beta,
        ceiling: beta,
    };
    let mut prop = Propagation::default();
    let d = direct(source, listener);
    let origin = d.delay;
    prop.paths.push(d);
    add_images(&mut prop.paths, &bx, source, listener, cfg.max_order, &[1.0; MAX_BANDS], 0.0);
    if cfg.tail {
        let absorbers = Absorbers { objects: [objects_m2; MAX_BANDS], ..Absorbers::default() };
        let room = RoomAcoustics::furnished(size, a, a, a, &absorbers);
        prop.tail = Some(tail(&room, origin, &[1.0; MAX_BANDS], cfg.max_order, 1));
    }
    prop
}
