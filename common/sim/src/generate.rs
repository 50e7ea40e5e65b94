//! Procedural scene generation.
//!
//! A building footprint (one rectangle, or two for an L-shaped plan) is cut
//! into rooms by binary space partitioning; mp3d-like homes first get a
//! corridor along their long axis. Adjacent rooms are joined by doors along a
//! random spanning tree plus a few extra loops, so every room is reachable.
//! Furniture is then placed room by room, and a placement is undone whenever
//! it would cut the walkable space in two, so the finished navigation graph is
//! one connected component by construction.
//!
//! Everything is drawn from one [`Rng`] seeded by the scene's set and index:
//! the same scene comes out on every machine. Last, each room gets its soft
//! furnishings (rugs, curtains, textiles: acoustics only) from a second
//! stream derived from the same seed, so the layout draws are untouched by
//! them.

use crate::material::Material;
use crate::rng::{seed_from, Random, Rng};
use crate::scene::{Axis, Furnishings, Furniture, FurnitureKind, Opening, Rect, Room, RoomKind, Scene};

/// The style of building a scene is drawn as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Multi-room apartment (replica-like `apartment_*`).
    Apartment,
    /// Smaller apartment (replica-like `frl_apartment_*`).
    SmallApartment,
    /// Office floor with a few rooms.
    Office,
    /// One or two rooms.
    SingleRoom,
    /// Hotel room with a bathroom.
    Hotel,
    /// Large multi-room home with a corridor (mp3d-like).
    Home,
}

/// Size and shape parameters of a style.
struct Params {
    /// Footprint width and depth ranges in metres.
    width_m: (f64, f64),
    depth_m: (f64, f64),
    /// Shortest room side in metres.
    min_room_m: f64,
    /// Room-count range (corridor not counted).
    rooms: (usize, usize),
    /// Probability of an L-shaped footprint.
    l_shape: f64,
    /// Probability of a corridor.
    corridor: f64,
    /// Door width in metres.
    door_m: f64,
    /// Ceiling height range in metres.
    height_m: (f64, f64),
}

impl Style {
    fn params(self) -> Params {
        match self {
            Style::Apartment => Params {
                width_m: (9.0, 13.0),
                depth_m: (7.0, 10.0),
                min_room_m: 2.5,
                rooms: (4, 6),
                l_shape: 0.5,
                corridor: 0.0,
                door_m: 1.0,
                height_m: (2.5, 3.0),
            },
            Style::SmallApartment => Params {
                width_m: (7.0, 10.0),
                depth_m: (6.0, 8.5),
                min_room_m: 2.5,
                rooms: (3, 5),
                l_shape: 0.4,
                corridor: 0.0,
                door_m: 1.0,
                height_m: (2.4, 2.8),
            },
            Style::Office => Params {
                width_m: (6.0, 9.5),
                depth_m: (5.0, 8.0),
                min_room_m: 2.5,
                rooms: (1, 3),
                l_shape: 0.2,
                corridor: 0.0,
                door_m: 1.0,
                height_m: (2.7, 3.2),
            },
            Style::SingleRoom => Params {
                width_m: (5.0, 8.0),
                depth_m: (4.0, 6.5),
                min_room_m: 2.5,
                rooms: (1, 2),
                l_shape: 0.0,
                corridor: 0.0,
                door_m: 1.0,
                height_m: (2.5, 2.9),
            },
            Style::Hotel => Params {
                width_m: (6.0, 9.0),
                depth_m: (4.5, 6.5),
                min_room_m: 2.0,
                rooms: (2, 3),
                l_shape: 0.0,
                corridor: 0.0,
                door_m: 1.0,
                height_m: (2.5, 2.8),
            },
            Style::Home => Params {
                width_m: (14.0, 28.0),
                depth_m: (10.0, 20.0),
                min_room_m: 3.0,
                rooms: (5, 12),
                l_shape: 0.4,
                corridor: 0.8,
                door_m: 1.0,
                height_m: (2.4, 3.4),
            },
        }
    }
}

/// Generates one scene.
pub fn generate(name: &str, style: Style, grid: f32, seed: u64) -> Scene {
    let mut rng = Rng::new(seed);
    let p = style.params();
    let cells = |m: f64| ((m / grid as f64).round() as u32).max(1);
    let w = cells(rng.uniform(p.width_m.0, p.width_m.1));
    let h = cells(rng.uniform(p.depth_m.0, p.depth_m.1));
    let min_room = cells(p.min_room_m);
    let target_rooms = rng.range(p.rooms.0, p.rooms.1);

    // Footprint: one rectangle, or a main block plus a narrower wing.
    let mut blocks = vec![Rect { x0: 0, y0: 0, x1: w, y1: h }];
    if rng.chance(p.l_shape) && h >= 3 * min_room && w >= 3 * min_room {
        let wing_h = rng.range_u32(min_room, h - 2 * min_room);
        let wing_w = rng.range_u32(min_room.max(w / 3), w - min_room);
        let main = Rect { x0: 0, y0: 0, x1: w, y1: h - wing_h };
        let wing = if rng.chance(0.5) {
            Rect { x0: 0, y0: h - wing_h, x1: wing_w, y1: h }
        } else {
            Rect { x0: w - wing_w, y0: h - wing_h, x1: w, y1: h }
        };
        blocks = vec![main, wing];
    }

    // Corridor across the main block, along its long axis.
    let mut corridor = None;
    if rng.chance(p.corridor) {
        let main = blocks[0];
        let cw = cells(rng.uniform(1.0, 2.0));
        if main.w() >= main.h() && main.h() >= 2 * min_room + cw {
            let y = rng.range_u32(min_room, main.h() - min_room - cw) + main.y0;
            corridor = Some(Rect { x0: main.x0, y0: y, x1: main.x1, y1: y + cw });
            blocks[0] = Rect { y1: y, ..main };
            blocks.insert(1, Rect { y0: y + cw, ..main });
        } else if main.w() >= 2 * min_room + cw {
            let x = rng.range_u32(min_room, main.w() - min_room - cw) + main.x0;
            corridor = Some(Rect { x0: x, y0: main.y0, x1: x + cw, y1: main.y1 });
            blocks[0] = Rect { x1: x, ..main };
            blocks.insert(1, Rect { x0: x + cw, ..main });
        }
    }

    // Rooms per block in proportion to area.
    let total: u32 = blocks.iter().map(Rect::area).sum();
    let mut rects = Vec::new();
    for b in &blocks {
        let share = ((target_rooms as f64 * b.area() as f64 / total as f64).round() as usize).max(1);
        rects.extend(partition(&mut rng, *b, min_room, share));
    }

    let base_height = rng.uniform(p.height_m.0, p.height_m.1);
    let kinds = assign_kinds(&mut rng, style, &rects);
    let mut rooms: Vec<Room> = rects
        .iter()
        .zip(&kinds)
        .map(|(&rect, &kind)| make_room(&mut rng, kind, rect, grid, base_height, p.height_m))
        .collect();
    if let Some(rect) = corridor {
        let mut c = make_room(&mut rng, RoomKind::Corridor, rect, grid, base_height, p.height_m);
        c.height = c.height.min(base_height as f32);
        rooms.push(c);
    }

    let door = cells(p.door_m);
    let openings = place_doors(&mut rng, &rooms, door, style);
    let bare = Scene::build(name.to_string(), grid, w, h, rooms.clone(), Vec::new(), openings.clone());
    let furniture = place_furniture(&mut rng, &bare, grid);
    let scene = Scene::build(name.to_string(), grid, w, h, rooms, furniture, openings);
    let furnishings = furnish(&mut Rng::new(seed_from(&[&"furnishings", &seed])), &scene);
    scene.with_furnishings(furnishings)
}

/// Splits `rect` into up to `target` rectangles with no side below `min`,
/// always cutting the largest piece that can still be cut.
fn partition(rng: &mut Rng, rect: Rect, min: u32, target: usize) -> Vec<Rect> {
    let mut leaves = vec![rect];
    while leaves.len() < target {
        let splittable = |r: &Rect| r.w() >= 2 * min || r.h() >= 2 * min;
        let Some(i) = (0..leaves.len())
            .filter(|&i| splittable(&leaves[i]))
            .max_by_key(|&i| (leaves[i].area(), std::cmp::Reverse(i)))
        else {
            break;
        };
        let r = leaves.swap_remove(i);
        let vertical = if r.w() >= 2 * min && r.h() >= 2 * min {
            // Prefer cutting across the long side; squarish rooms look right.
            if r.w() == r.h() {
                rng.chance(0.5)
            } else {
                r.w() > r.h()
            }
        } else {
            r.w() >= 2 * min
        };
        if vertical {
            let x = r.x0 + rng.range_u32(min, r.w() - min);
            leaves.push(Rect { x1: x, ..r });
            leaves.push(Rect { x0: x, ..r });
        } else {
            let y = r.y0 + rng.range_u32(min, r.h() - min);
            leaves.push(Rect { y1: y, ..r });
            leaves.push(Rect { y0: y, ..r });
        }
    }
    // Row-major order of the rooms' corners, independent of the cutting order.
    leaves.sort_by_key(|r| (r.y0, r.x0));
    leaves
}

fn assign_kinds(rng: &mut Rng, style: Style, rects: &[Rect]) -> Vec<RoomKind> {
    // Largest room first gets the first kind of the style's list.
    let mut order: Vec<usize> = (0..rects.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(rects[i].area()), i));
    let list: &[RoomKind] = match style {
        Style::Apartment | Style::SmallApartment | Style::Home => &[
            RoomKind::Living,
            RoomKind::Kitchen,
            RoomKind::Bedroom,
            RoomKind::Bedroom,
            RoomKind::Office,
            RoomKind::Bedroom,
            RoomKind::Living,
            RoomKind::Storage,
        ],
        Style::Office => &[RoomKind::Office, RoomKind::Meeting, RoomKind::Storage],
        Style::SingleRoom => &[RoomKind::Living, RoomKind::Bedroom],
        Style::Hotel => &[RoomKind::HotelRoom, RoomKind::Bathroom, RoomKind::Storage],
    };
    let mut kinds = vec![RoomKind::Storage; rects.len()];
    for (rank, &i) in order.iter().enumerate() {
        kinds[i] = list[rank % list.len()];
    }
    // The smallest room of a home is its bathroom.
    if matches!(style, Style::Apartment | Style::SmallApartment | Style::Home) && rects.len() >= 3 {
        kinds[*order.last().expect("non-empty")] = RoomKind::Bathroom;
        if rects.len() >= 8 && rng.chance(0.7) {
            kinds[order[order.len() - 2]] = RoomKind::Bathroom;
        }
    }
    kinds
}

/// Floor area from which an office or meeting room is open-plan, under a
/// suspended acoustic ceiling, m².
const OPEN_PLAN_M2: f32 = 40.0;

fn make_room(rng: &mut Rng, kind: RoomKind, rect: Rect, grid: f32, base: f64, range: (f64, f64)) -> Room {
    let height = (base + rng.uniform(-0.25, 0.25)).clamp(range.0, range.1 + 0.2) as f32;
    let (wall, floor, ceiling) = match kind {
        RoomKind::Bathroom => (Material::Tile, Material::Tile, Material::Plaster),
        RoomKind::Kitchen => (
            *rng.pick(&[Material::Tile, Material::Plaster, Material::Drywall]),
            *rng.pick(&[Material::Tile, Material::WoodFloor]),
            Material::Plaster,
        ),
        RoomKind::Office | RoomKind::Meeting => {
            // Walls and a hard ceiling in one draw (the scenes' layouts hang
            // on the number of draws). Open-plan rooms (floor at least
            // `OPEN_PLAN_M2`) sit under a suspended mineral-fibre ceiling;
            // cellular offices and meeting rooms under gypsum or plaster.
            let (wall, hard) = *rng.pick(&[
                (Material::Drywall, Material::Drywall),
                (Material::Glass, Material::Drywall),
                (Material::Plaster, Material::Plaster),
                (Material::Concrete, Material::Plaster),
            ]);
            let open_plan = rect.area() as f32 * grid * grid >= OPEN_PLAN_M2;
            (wall, Material::Carpet, if open_plan { Material::CeilingTile } else { hard })
        }
        RoomKind::Corridor | RoomKind::Storage => (
            *rng.pick(&[Material::Plaster, Material::Concrete, Material::Drywall]),
            *rng.pick(&[Material::WoodFloor, Material::Concrete, Material::Tile]),
            *rng.pick(&Material::CEILINGS),
        ),
        RoomKind::Living | RoomKind::Bedroom | RoomKind::HotelRoom => (
            *rng.pick(&Material::WALLS),
            *rng.pick(&[Material::Carpet, Material::WoodFloor]),
            *rng.pick(&[Material::Plaster, Material::Drywall]),
        ),
    };
    Room { kind, rect, height, wall, floor, ceiling }
}

/// A boundary segment two rooms share: the line and the cells along it.
fn shared_boundary(a: &Rect, b: &Rect) -> Option<(Axis, u32, u32, u32)> {
    let span = |lo0: u32, hi0: u32, lo1: u32, hi1: u32| {
        let (lo, hi) = (lo0.max(lo1), hi0.min(hi1));
        (lo < hi).then_some((lo, hi))
    };
    if a.x1 == b.x0 || b.x1 == a.x0 {
        let pos = if a.x1 == b.x0 { a.x1 } else { a.x0 };
        span(a.y0, a.y1, b.y0, b.y1).map(|(lo, hi)| (Axis::Vertical, pos, lo, hi))
    } else if a.y1 == b.y0 || b.y1 == a.y0 {
        let pos = if a.y1 == b.y0 { a.y1 } else { a.y0 };
        span(a.x0, a.x1, b.x0, b.x1).map(|(lo, hi)| (Axis::Horizontal, pos, lo, hi))
    } else {
        None
    }
}

fn place_doors(rng: &mut Rng, rooms: &[Room], door: u32, style: Style) -> Vec<Opening> {
    struct Candidate {
        a: usize,
        b: usize,
        axis: Axis,
        pos: u32,
        lo: u32,
        hi: u32,
        corridor: bool,
    }
    let mut cands = Vec::new();
    for a in 0..rooms.len() {
        for b in a + 1..rooms.len() {
            if let Some((axis, pos, lo, hi)) = shared_boundary(&rooms[a].rect, &rooms[b].rect) {
                if hi - lo >= door {
                    let corridor = rooms[a].kind == RoomKind::Corridor || rooms[b].kind == RoomKind::Corridor;
                    cands.push(Candidate { a, b, axis, pos, lo, hi, corridor });
                }
            }
        }
    }
    rng.shuffle(&mut cands);
    // Rooms on a corridor open onto it before anything else.
    cands.sort_by_key(|c| !c.corridor);

    let mut parent: Vec<usize> = (0..rooms.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let mut openings = Vec::new();
    for c in &cands {
        let (ra, rb) = (find(&mut parent, c.a), find(&mut parent, c.b));
        let tree_edge = ra != rb;
        if !tree_edge && !rng.chance(0.25) {
            continue;
        }
        parent[ra] = rb;
        let open_plan = style != Style::Hotel
            && !c.corridor
            && matches!(rooms[c.a].kind, RoomKind::Living | RoomKind::Kitchen)
            && matches!(rooms[c.b].kind, RoomKind::Living | RoomKind::Kitchen)
            && rng.chance(0.5);
        let width = if open_plan { (c.hi - c.lo).saturating_sub(2).max(door) } else { door };
        let from = c.lo + rng.range_u32(0, c.hi - c.lo - width);
        openings.push(Opening { axis: c.axis, pos: c.pos, from, to: from + width });
    }
    openings
}

/// A furniture template: kind, size in metres (along, across), height and
/// display colour.
type Template = (FurnitureKind, f64, f64, f32, [u8; 3]);

/// Furniture templates of a room kind.
fn templates(kind: RoomKind) -> &'static [Template] {
    use FurnitureKind as K;
    const BED: Template = (K::Bed, 2.0, 1.5, 0.55, [200, 190, 230]);
    const SOFA: Template = (K::Sofa, 2.0, 0.9, 0.8, [90, 120, 90]);
    const TABLE: Template = (K::Table, 1.2, 0.8, 0.75, [140, 100, 60]);
    const CABINET: Template = (K::Cabinet, 1.0, 0.5, 2.0, [110, 80, 50]);
    const DESK: Template = (K::Desk, 1.5, 0.7, 0.75, [160, 140, 110]);
    const SHELF: Template = (K::Shelf, 1.0, 0.5, 1.8, [120, 90, 70]);
    const PLANT: Template = (K::Plant, 0.5, 0.5, 1.2, [60, 140, 60]);
    const COUNTER: Template = (K::Counter, 2.0, 0.6, 0.9, [180, 180, 170]);
    const SINK: Template = (K::Sink, 0.6, 0.5, 0.85, [230, 230, 235]);
    match kind {
        RoomKind::Living => &[SOFA, TABLE, SHELF, PLANT, CABINET],
        RoomKind::Kitchen => &[COUNTER, TABLE, CABINET],
        RoomKind::Bedroom | RoomKind::HotelRoom => &[BED, CABINET, DESK, PLANT],
        RoomKind::Bathroom => &[SINK],
        RoomKind::Office => &[DESK, DESK, SHELF, PLANT, CABINET],
        RoomKind::Meeting => &[TABLE, SHELF, PLANT],
        RoomKind::Storage => &[SHELF, CABINET],
        RoomKind::Corridor => &[PLANT],
    }
}

fn place_furniture(rng: &mut Rng, bare: &Scene, grid: f32) -> Vec<Furniture> {
    let (w, h) = (bare.width, bare.height);
    let mut blocked = vec![false; (w * h) as usize];
    // Cells right beside a door stay clear.
    let mut keep_clear = vec![false; (w * h) as usize];
    for o in &bare.openings {
        for t in o.from..o.to {
            let pair = match o.axis {
                Axis::Vertical => [(o.pos.wrapping_sub(1), t), (o.pos, t)],
                Axis::Horizontal => [(t, o.pos.wrapping_sub(1)), (t, o.pos)],
            };
            for (x, y) in pair {
                if x < w && y < h {
                    keep_clear[(y * w + x) as usize] = true;
                }
            }
        }
    }
    let walkable_total = (0..w * h).filter(|&c| bare.walkable(c % w, c / w)).count();
    let cells = |m: f64| ((m / grid as f64).round() as u32).max(1);

    let mut furniture = Vec::new();
    let mut blocked_total = 0usize;
    for room in &bare.rooms {
        let r = room.rect;
        let area_m2 = r.area() as f64 * (grid * grid) as f64;
        let wanted = ((area_m2 / 7.0).round() as usize).min(6);
        let budget = (r.area() as f64 * 0.3) as u32;
        let mut used = 0;
        let mut placed = 0;
        for _attempt in 0..wanted * 8 {
            if placed == wanted {
                break;
            }
            let &(kind, along, across, height, colour) = rng.pick(templates(room.kind));
            let (mut fw, mut fh) = (cells(along), cells(across));
            if rng.chance(0.5) {
                std::mem::swap(&mut fw, &mut fh);
            }
            if fw >= r.w() || fh >= r.h() || used + fw * fh > budget {
                continue;
            }
            // Mostly against a wall, like real furniture.
            let x0 = r.x0 + rng.range_u32(0, r.w() - fw);
            let y0 = r.y0 + rng.range_u32(0, r.h() - fh);
            let (x0, y0) = match rng.below(5) {
                0 => (r.x0, y0),
                1 => (r.x1 - fw, y0),
                2 => (x0, r.y0),
                3 => (x0, r.y1 - fh),
                _ => (x0, y0),
            };
            let rect = Rect { x0, y0, x1: x0 + fw, y1: y0 + fh };
            let cells_of = || {
                (rect.y0..rect.y1).flat_map(move |y| (rect.x0..rect.x1).map(move |x| (y * w + x) as usize))
            };
            if cells_of().any(|c| blocked[c] || keep_clear[c]) {
                continue;
            }
            for c in cells_of() {
                blocked[c] = true;
            }
            if connected_count(bare, &blocked) + blocked_total + (fw * fh) as usize != walkable_total {
                for c in cells_of() {
                    blocked[c] = false;
                }
                continue;
            }
            used += fw * fh;
            blocked_total += (fw * fh) as usize;
            placed += 1;
            let jitter = rng.uniform(-0.05, 0.05) as f32;
            furniture.push(Furniture { kind, rect, height: height + jitter, colour });
        }
    }
    furniture
}

// Soft furnishings and acoustics targets. What a room kind holds (below) is
// sized so that rooms reverberate as furnished rooms do, at mid band
// (500 Hz and 1 kHz, T30), checked on every room of both sets by
// `common/acoustics/tests/furnished.rs` and shown by `mastavn scenes acoustics`:
// - living rooms and bedrooms: 0.3–0.7 s. Building acoustics takes T0 = 0.5 s
//   as the reference reverberation time of furnished dwelling rooms
//   (ISO 16283-1); 50 British living rooms averaged 0.69 s at 125 Hz falling
//   to 0.4 s at 8 kHz (Jackson and Leventhall), 16 better-furnished ones
//   measured by BBC engineers 0.35–0.45 s (both as reported in Everest and
//   Pohlmann, *Master Handbook of Acoustics*, ch. 11); Díaz and Pedrero,
//   measuring 11,457 furnished bedrooms and living rooms of dwellings
//   (doi:10.1260/147547308784050179), found the two alike at equal size and
//   the time rising with the room's volume.
// - kitchens and bathrooms: longer (hard, bare surfaces) but well under the
//   2–3 s of empty rooms: median below 1.5 s.
// - corridors and halls: up to about 1 s.
// - offices and meeting rooms: median 0.4–0.8 s, the range the furnished-
//   acoustics issue asks for. Open-plan rooms (`OPEN_PLAN_M2`) under a
//   mineral-fibre suspended ceiling over carpet come out at 0.27–0.44 s;
//   cellular rooms under gypsum or plaster, with blinds and upholstered
//   chairs, at 0.36–1.05 s (the longest: plaster on plaster).

/// How a room kind is furnished beyond its furniture boxes.
struct Soft {
    /// Chance of a rug (on a carpeted floor, a third of it), and the share
    /// of the floor it covers.
    rug: (f64, (f64, f64)),
    /// Chance that a window has curtains.
    curtains: f64,
    /// Loose textiles, m² of cloth.
    textile_m2: (f64, f64),
}

/// One window per this many metres of exterior wall (rounded), at least one
/// where there are [`MIN_WINDOW_WALL_M`], at most [`MAX_WINDOWS`] a room.
const WALL_M_PER_WINDOW: f32 = 4.5;
const MIN_WINDOW_WALL_M: f32 = 1.5;
const MAX_WINDOWS: usize = 3;

/// A pair of curtains, drawn open beside its window: two 0.75 m wide panels
/// from 0.2 m below the ceiling to 0.2 m above the floor.
fn curtain_pair_m2(height: f32) -> f32 {
    2.0 * 0.75 * (height - 0.4)
}

fn soft(room: &Room) -> Soft {
    match room.kind {
        RoomKind::Living => Soft { rug: (0.85, (0.25, 0.45)), curtains: 0.85, textile_m2: (1.0, 2.5) },
        RoomKind::Bedroom | RoomKind::HotelRoom => {
            Soft { rug: (0.6, (0.15, 0.3)), curtains: 0.9, textile_m2: (1.0, 2.5) }
        }
        RoomKind::Kitchen => Soft { rug: (0.25, (0.05, 0.1)), curtains: 0.4, textile_m2: (0.2, 0.5) },
        // A bath mat and towels; the fraction is of a 1 m² mat.
        RoomKind::Bathroom => Soft { rug: (1.0, (0.6, 1.2)), curtains: 0.0, textile_m2: (1.5, 3.0) },
        // The upholstered chairs, pinboards and files as textiles; fabric
        // blinds or curtains at most windows of a room without an acoustic
        // ceiling (under one, the ceiling does the damping).
        RoomKind::Office | RoomKind::Meeting => Soft {
            rug: (0.0, (0.0, 0.0)),
            curtains: if room.ceiling == Material::CeilingTile { 0.0 } else { 0.7 },
            textile_m2: (1.5, 3.0),
        },
        RoomKind::Corridor => Soft { rug: (0.5, (0.15, 0.3)), curtains: 0.0, textile_m2: (0.3, 1.0) },
        RoomKind::Storage => Soft { rug: (0.0, (0.0, 0.0)), curtains: 0.0, textile_m2: (0.5, 2.0) },
    }
}

/// The soft furnishings of every room of `scene`.
fn furnish(rng: &mut Rng, scene: &Scene) -> Vec<Furnishings> {
    scene
        .rooms
        .iter()
        .enumerate()
        .map(|(i, room)| {
            let s = soft(room);
            let floor_m2 = room.rect.area() as f32 * scene.grid * scene.grid;
            let rug_chance = if room.floor == Material::Carpet { s.rug.0 / 3.0 } else { s.rug.0 };
            let share = rng.uniform(s.rug.1 .0, s.rug.1 .1) as f32;
            let rug_m2 = if !rng.chance(rug_chance) {
                0.0
            } else if room.kind == RoomKind::Bathroom {
                share.min(floor_m2 / 2.0)
            } else {
                share * floor_m2
            };
            let wall = scene.exterior_wall_m(i);
            let windows = if wall < MIN_WINDOW_WALL_M {
                0
            } else {
                ((wall / WALL_M_PER_WINDOW).round() as usize).clamp(1, MAX_WINDOWS)
            };
            let curtained = (0..windows).filter(|_| rng.chance(s.curtains)).count();
            let curtain_m2 = curtained as f32 * curtain_pair_m2(room.height);
            let textile_m2 = rng.uniform(s.textile_m2.0, s.textile_m2.1) as f32;
            Furnishings { rug_m2, curtain_m2, textile_m2 }
        })
        .collect()
}

/// Size of the walkable component containing the first free cell.
fn connected_count(scene: &Scene, blocked: &[bool]) -> usize {
    let (w, h) = (scene.width, scene.height);
    let free = |x: u32, y: u32| scene.walkable(x, y) && !blocked[(y * w + x) as usize];
    let Some(start) = (0..w * h).find(|&c| free(c % w, c / w)) else {
        return 0;
    };
    let mut seen = vec![false; (w * h) as usize];
    let mut stack = vec![start];
    seen[start as usize] = true;
    let mut count = 0;
    while let Some(c) = stack.pop() {
        count += 1;
        let (x, y) = (c % w, c / w);
        let mut visit = |nx: u32, ny: u32| {
            let n = ny * w + nx;
            if !seen[n as usize] && free(nx, ny) && !scene.wall_between(x, y, nx, ny) {
                seen[n as usize] = true;
                stack.push(n);
            }
        };
        if x > 0 {
            visit(x - 1, y);
        }
        if x + 1 < w {
            visit(x + 1, y);
        }
        if y > 0 {
            visit(x, y - 1);
        }
        if y + 1 < h {
            visit(x, y + 1);
        }
    }
    count
}
