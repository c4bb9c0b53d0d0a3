//! Rooms the person works in: floor, walls, table finish, lighting and furniture drawn from a
//! seed, assembled with a task's scene pieces (the same objects the robot's tasks use, from
//! [`crate::tasks::TaskInstance::scene`]), table clutter, the hand and the chest camera into one
//! MJCF model.
//!
//! The world frame is the task frame of [`crate::tasks`]: the table top at
//! [`crate::scene::TABLE_TOP_Z`], the objects where the robot's tasks put them; the person stands
//! on the table's −x side.
//!
//! ```
//! use rand::SeedableRng;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let room = rpx_sim::human::room::RoomStyle::sample(0, &mut rng);
//! assert!(room.assets().contains("room0_floor"));
//! ```
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::scene::{TABLE_CENTER, TABLE_HALF, TABLE_TOP_Z};

/// Floor height (the robot world's floor).
pub const FLOOR_Z: f64 = -0.91;
/// Room extent in x (behind the person, beyond the table) and half width in y.
pub const ROOM_X: [f64; 2] = [-3.0, 2.4];
pub const ROOM_HALF_Y: f64 = 2.6;
/// Name of the chest camera and its mocap body.
pub const CHEST_CAMERA: &str = "chest_d455";
/// The chest camera's vertical field of view (degrees): the D455's depth field is 87°×58°, and
/// colour aligned to depth keeps its 58° vertical field at 640×480 (4:3, square pixels). (Its
/// colour sensor sees 90°×65°, but pixels beyond the depth field carry no depth.) Wider than the
/// head D415's 42°, which it had by mistake until 2026-12-22: the stabiliser sees more of the
/// static room, and the hand stays in view until it has left the task.
pub const CHEST_FOVY_DEG: f64 = 58.0;
pub const CHEST_BODY: &str = "chest_mount";

/// One room's look.
#[derive(Debug, Clone, PartialEq)]
pub struct RoomStyle {
    pub id: usize,
    floor: String,
    wall: [f64; 3],
    table: String,
    lights: Vec<String>,
    ambient: f64,
    furniture: String,
}

fn colour(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> [f64; 3] {
    let base = rng.random_range(lo..hi);
    let tint = [rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08)];
    tint.map(|t| (base + t).clamp(0.02, 0.98))
}

fn c3(c: [f64; 3]) -> String {
    format!("{:.3} {:.3} {:.3}", c[0], c[1], c[2])
}

impl RoomStyle {
    /// Draw room `id`'s look.
    pub fn sample(id: usize, rng: &mut ChaCha8Rng) -> Self {
        let (f1, f2) = (colour(rng, 0.25, 0.7), colour(rng, 0.2, 0.6));
        let floor = match rng.random_range(0..3) {
            // Tiles, planks (stripes of two tones), carpet.
            0 => format!(
                r#"<texture name="room{id}_floor_tex" type="2d" builtin="checker" mark="edge" markrgb="{m}" rgb1="{a}" rgb2="{b}" width="256" height="256"/>
    <material name="room{id}_floor" texture="room{id}_floor_tex" texrepeat="{r} {r}" reflectance="0.05"/>"#,
                a = c3(f1),
                b = c3(f1.map(|v| v * 0.92)),
                m = c3(f2.map(|v| v * 0.5)),
                r = rng.random_range(6..14)
            ),
            1 => format!(
                r#"<texture name="room{id}_floor_tex" type="2d" builtin="gradient" rgb1="{a}" rgb2="{b}" width="256" height="256"/>
    <material name="room{id}_floor" texture="room{id}_floor_tex" texrepeat="{r} 1"/>"#,
                a = c3([f1[0] * 1.1, f1[1] * 0.85, f1[2] * 0.6]),
                b = c3([f1[0] * 0.8, f1[1] * 0.6, f1[2] * 0.4]),
                r = rng.random_range(12..30)
            ),
            _ => format!(
                r#"<texture name="room{id}_floor_tex" type="2d" builtin="checker" rgb1="{a}" rgb2="{b}" width="512" height="512"/>
    <material name="room{id}_floor" texture="room{id}_floor_tex" texrepeat="60 60"/>"#,
                a = c3(f2),
                b = c3(f2.map(|v| v * 0.95)),
            ),
        };
        let wall = colour(rng, 0.55, 0.92);
        let t = colour(rng, 0.2, 0.85);
        let table = format!(
            r#"<texture name="room{id}_table_tex" type="2d" builtin="{kind}" rgb1="{a}" rgb2="{b}" width="256" height="256"/>
    <material name="room{id}_table" texture="room{id}_table_tex" texrepeat="{r} {r}" specular="{s}" shininess="0.3"/>"#,
            kind = if rng.random_bool(0.5) { "gradient" } else { "flat" },
            a = c3(t),
            b = c3(t.map(|v| v * 0.85)),
            r = rng.random_range(1..4),
            s = rng.random_range(0.1..0.5)
        );
        let n_lights = rng.random_range(1..=3);
        let mut lights = Vec::new();
        for k in 0..n_lights {
            let warm = rng.random_range(-0.1..0.1);
            let d = rng.random_range(0.45..0.8);
            lights.push(format!(
                r#"<light name="room{id}_light{k}" pos="{x:.2} {y:.2} {z:.2}" dir="{dx:.2} {dy:.2} -1" diffuse="{r:.3} {g:.3} {b:.3}" specular="0.1 0.1 0.1" castshadow="{shadow}"/>"#,
                x = rng.random_range(-1.0..1.5),
                y = rng.random_range(-1.5..1.5),
                z = rng.random_range(1.3..1.9),
                dx = rng.random_range(-0.3..0.3),
                dy = rng.random_range(-0.3..0.3),
                r = d * (1.0 + warm),
                g = d,
                b = d * (1.0 - warm),
                shadow = k == 0
            ));
        }
        let ambient = rng.random_range(0.25..0.4);
        // Furniture along the walls: cabinets, a shelf, a chair, a plant.
        let mut furniture = String::new();
        let n = rng.random_range(2..=5);
        for k in 0..n {
            let side = rng.random_range(0..3);
            let (x, y) = match side {
                0 => (ROOM_X[1] - 0.35, rng.random_range(-2.0..2.0)),
                1 => (rng.random_range(-2.5..1.8), ROOM_HALF_Y - 0.35),
                _ => (rng.random_range(-2.5..1.8), -ROOM_HALF_Y + 0.35),
            };
            // Keep the table's surroundings and the person's walkway clear.
            if x > -0.6 && x < 1.5 && y.abs() < 1.2 {
                continue;
            }
            let c = c3(colour(rng, 0.15, 0.8));
            let z = FLOOR_Z;
            furniture.push_str(&match rng.random_range(0..4) {
                0 => {
                    let (hx, hy, hz) = (rng.random_range(0.2..0.35), rng.random_range(0.2..0.5), rng.random_range(0.35..0.9));
                    format!("<geom name=\"room{id}_cabinet{k}\" type=\"box\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"{hx:.2} {hy:.2} {hz:.2}\" rgba=\"{c} 1\"/>\n", z + hz)
                }
                1 => format!(
                    "<geom name=\"room{id}_shelf{k}a\" type=\"box\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.2 0.4 0.02\" rgba=\"{c} 1\"/>\n<geom name=\"room{id}_shelf{k}b\" type=\"box\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.2 0.4 0.02\" rgba=\"{c} 1\"/>\n<geom name=\"room{id}_shelf{k}c\" type=\"box\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.2 0.02 0.8\" rgba=\"{c} 1\"/>\n",
                    z + 0.5,
                    z + 1.1,
                    z + 0.8
                ),
                2 => format!(
                    "<geom name=\"room{id}_chair{k}a\" type=\"box\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.22 0.22 0.03\" rgba=\"{c} 1\"/>\n<geom name=\"room{id}_chair{k}b\" type=\"box\" pos=\"{:.2} {y:.2} {:.3}\" size=\"0.03 0.22 0.25\" rgba=\"{c} 1\"/>\n<geom name=\"room{id}_chair{k}c\" type=\"cylinder\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.03 0.22\" rgba=\"0.2 0.2 0.2 1\"/>\n",
                    z + 0.45,
                    x + 0.2,
                    z + 0.72,
                    z + 0.22
                ),
                _ => format!(
                    "<geom name=\"room{id}_pot{k}\" type=\"cylinder\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.15 0.18\" rgba=\"{c} 1\"/>\n<geom name=\"room{id}_plant{k}\" type=\"ellipsoid\" pos=\"{x:.2} {y:.2} {:.3}\" size=\"0.3 0.3 0.45\" rgba=\"0.15 0.45 0.15 1\"/>\n",
                    z + 0.18,
                    z + 0.8
                ),
            });
        }
        RoomStyle { id, floor, wall, table, lights, ambient, furniture }
    }

    /// `<asset>` children of this room.
    pub fn assets(&self) -> String {
        format!("    {}\n    {}\n", self.floor, self.table)
    }

    /// Headlight ambient level.
    pub fn ambient(&self) -> f64 {
        self.ambient
    }

    /// `<worldbody>` children: lights, floor, walls, ceiling, table, furniture.
    pub fn bodies(&self) -> String {
        let id = self.id;
        let w = c3(self.wall);
        let [x0, x1] = ROOM_X;
        let hy = ROOM_HALF_Y;
        let (cx, hx) = ((x0 + x1) / 2.0, (x1 - x0) / 2.0);
        let hz = 1.3;
        let zc = FLOOR_Z + hz;
        let [tx, ty] = TABLE_CENTER;
        let [thx, thy] = TABLE_HALF;
        let leg = (TABLE_TOP_Z - FLOOR_Z) / 2.0;
        let mut s = String::new();
        for l in &self.lights {
            s.push_str(l);
            s.push('\n');
        }
        s.push_str(&format!(
            r#"<geom name="room_floor" type="plane" pos="0 0 {FLOOR_Z}" size="{hx} {hy} 0.1" material="room{id}_floor"/>
<geom name="room_wall_back" type="box" pos="{x0} 0 {zc}" size="0.05 {hy} {hz}" rgba="{w} 1"/>
<geom name="room_wall_front" type="box" pos="{x1} 0 {zc}" size="0.05 {hy} {hz}" rgba="{w} 1"/>
<geom name="room_wall_left" type="box" pos="{cx} {hy} {zc}" size="{hx} 0.05 {hz}" rgba="{w} 1"/>
<geom name="room_wall_right" type="box" pos="{cx} -{hy} {zc}" size="{hx} 0.05 {hz}" rgba="{w} 1"/>
<geom name="room_ceiling" type="box" pos="{cx} 0 {cz}" size="{hx} {hy} 0.05" rgba="0.92 0.92 0.9 1"/>
<body name="table" pos="{tx} {ty} {TABLE_TOP_Z}">
  <geom name="table_top" type="box" pos="0 0 -0.02" size="{thx} {thy} 0.02" material="room{id}_table"/>
  <geom name="table_leg1" type="box" pos="{lx} {ly} {lz}" size="0.03 0.03 {leg}" rgba="0.25 0.25 0.25 1"/>
  <geom name="table_leg2" type="box" pos="-{lx} {ly} {lz}" size="0.03 0.03 {leg}" rgba="0.25 0.25 0.25 1"/>
  <geom name="table_leg3" type="box" pos="{lx} -{ly} {lz}" size="0.03 0.03 {leg}" rgba="0.25 0.25 0.25 1"/>
  <geom name="table_leg4" type="box" pos="-{lx} -{ly} {lz}" size="0.03 0.03 {leg}" rgba="0.25 0.25 0.25 1"/>
</body>
{furniture}"#,
            cz = FLOOR_Z + 2.0 * hz,
            lx = thx - 0.05,
            ly = thy - 0.05,
            lz = -0.04 - leg + 0.02,
            furniture = self.furniture,
        ));
        s
    }
}

/// Extra things on the table (mugs, books, a bowl, a bottle) away from the task object at `avoid`
/// and from the person's reach corridor (between the person at x≈0.25 and the object).
pub fn table_clutter(rng: &mut ChaCha8Rng, avoid: [f64; 2], n: usize) -> String {
    let mut s = String::new();
    let mut placed: Vec<[f64; 2]> = Vec::new();
    let z0 = TABLE_TOP_Z;
    let mut tries = 0;
    while placed.len() < n && tries < 200 {
        tries += 1;
        let p = [rng.random_range(0.45..1.05), rng.random_range(-0.5..0.5)];
        let near_task = (p[0] - avoid[0]).hypot(p[1] - avoid[1]) < 0.32;
        let corridor = p[0] < avoid[0] + 0.1 && (p[1] - avoid[1]).abs() < 0.28;
        let crowded = placed.iter().any(|q| (q[0] - p[0]).hypot(q[1] - p[1]) < 0.14);
        if near_task || corridor || crowded {
            continue;
        }
        let k = placed.len();
        let c = c3(colour(rng, 0.15, 0.9));
        let yaw = rng.random_range(-1.5..1.5f64);
        let (x, y) = (p[0], p[1]);
        s.push_str(&match rng.random_range(0..4) {
            0 => format!(
                "<body name=\"clutter{k}\" pos=\"{x:.3} {y:.3} {:.3}\" euler=\"0 0 {yaw:.3}\"><geom type=\"cylinder\" size=\"0.04 0.05\" rgba=\"{c} 1\"/><geom type=\"box\" pos=\"0.05 0 0\" size=\"0.012 0.006 0.03\" rgba=\"{c} 1\"/></body>\n",
                z0 + 0.05
            ),
            1 => format!(
                "<body name=\"clutter{k}\" pos=\"{x:.3} {y:.3} {:.3}\" euler=\"0 0 {yaw:.3}\"><geom type=\"box\" size=\"0.1 0.075 0.015\" rgba=\"{c} 1\"/><geom type=\"box\" pos=\"0.002 0 0\" size=\"0.099 0.072 0.0152\" rgba=\"0.95 0.95 0.9 1\"/></body>\n",
                z0 + 0.015
            ),
            2 => format!(
                "<body name=\"clutter{k}\" pos=\"{x:.3} {y:.3} {:.3}\"><geom type=\"cylinder\" size=\"0.075 0.025\" rgba=\"{c} 1\"/><geom type=\"cylinder\" pos=\"0 0 0.02\" size=\"0.065 0.006\" rgba=\"0.9 0.85 0.7 1\"/></body>\n",
                z0 + 0.025
            ),
            _ => format!(
                "<body name=\"clutter{k}\" pos=\"{x:.3} {y:.3} {:.3}\"><geom type=\"cylinder\" size=\"0.035 0.09\" rgba=\"{c} 0.9\"/><geom type=\"cylinder\" pos=\"0 0 0.12\" size=\"0.014 0.03\" rgba=\"{c} 0.9\"/></body>\n",
                z0 + 0.09
            ),
        });
        placed.push(p);
    }
    s
}
