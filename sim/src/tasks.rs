//! The paper's tasks as MJCF scenes written for this project, each with its randomisation and its
//! success check, and a scripted oracle built from the scene's ground truth.
//!
//! Randomisation follows the paper's appendix in kind: the task object's position in an area of
//! the table, its orientation in a range, distractor objects in half of the seeds, and object
//! swaps (colour/size variants) where the paper swaps objects. Everything derives from the seed
//! (ChaCha8), so a seed always gives the same scene.
//!
//! ```no_run
//! use rpx_sim::tasks::{TaskKind, TaskInstance};
//! let t = TaskInstance::new(TaskKind::GraspCan, 7);
//! let mut w = t.build_world().unwrap();
//! let check = t.evaluate(&w, &Default::default());
//! assert!(!check.success); // nothing was done yet
//! ```
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::robot::READY_QPOS;
use crate::scene::{SceneXml, TABLE_TOP_Z};
use crate::world::World;
use crate::SimError;

/// The tasks the simulated world provides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    GraspCan,
    GraspBeer,
    PickUpPhone,
    OpenBox,
    CloseMicrowave,
    PushRack,
    WipeMarker,
    TurnOnLight,
}

impl TaskKind {
    pub const ALL: [TaskKind; 8] = [
        TaskKind::GraspCan,
        TaskKind::GraspBeer,
        TaskKind::PickUpPhone,
        TaskKind::OpenBox,
        TaskKind::CloseMicrowave,
        TaskKind::PushRack,
        TaskKind::WipeMarker,
        TaskKind::TurnOnLight,
    ];

    pub fn name(self) -> &'static str {
        match self {
            TaskKind::GraspCan => "grasp_can",
            TaskKind::GraspBeer => "grasp_beer",
            TaskKind::PickUpPhone => "pick_up_phone",
            TaskKind::OpenBox => "open_box",
            TaskKind::CloseMicrowave => "close_microwave",
            TaskKind::PushRack => "push_rack",
            TaskKind::WipeMarker => "wipe_marker",
            TaskKind::TurnOnLight => "turn_on_light",
        }
    }

    /// Whether the task's object is free and must be held (a drop can happen).
    pub fn is_grasp(self) -> bool {
        matches!(self, TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone)
    }

    /// The language command a person would give.
    pub fn command(self) -> &'static str {
        match self {
            TaskKind::GraspCan => "grasp the can",
            TaskKind::GraspBeer => "grasp the beer",
            TaskKind::PickUpPhone => "pick up the phone",
            TaskKind::OpenBox => "open the box",
            TaskKind::CloseMicrowave => "close the microwave",
            TaskKind::PushRack => "push the rack into the dishwasher",
            TaskKind::WipeMarker => "wipe the marker off the table",
            TaskKind::TurnOnLight => "turn on the light",
        }
    }

    pub fn parse(s: &str) -> Result<TaskKind, SimError> {
        TaskKind::ALL.iter().copied().find(|t| t.name() == s).ok_or_else(|| SimError::Task {
            task: s.into(),
            msg: format!(
                "unknown task; known: {}",
                TaskKind::ALL.iter().map(|t| t.name()).collect::<Vec<_>>().join(", ")
            ),
        })
    }
}

impl std::fmt::Display for TaskKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Box task: distance from the lid's hinge to where the oracle pinches its tab (m; the tab spans
/// 0.14–0.17, the lid ends at 0.142), and the lid angle it carries the tab to (rad: past upright,
/// so the lid falls open onto its 2.2 rad stop; the check asks for > 0.5).
pub const BOX_TAB_FROM_HINGE: f64 = 0.158;
pub const BOX_OPEN_TARGET: f64 = 1.9;
/// Microwave task: where along the door (m from the hinge) the oracle pushes it.
pub const MICROWAVE_PUSH_RADIUS: f64 = 0.30;
/// How far past closed (rad) the oracle's push aims: enough to seat the door on its stop, little
/// enough not to press the arm against it.
pub const MICROWAVE_OVERSHOOT: f64 = 0.015;

/// Push-rack task: how far out (m) the oracle leaves the rack (the check asks for ≤ 0.05).
pub const RACK_PUSH_TARGET: f64 = 0.01;

/// Marker spot of the wipe task: a grid of ink cells on the table.
pub const WIPE_CELLS: [usize; 2] = [10, 6];
pub const WIPE_CELL: f64 = 0.01;

/// Hard spatial generalisation (the paper's object on top of another object): a stacked scene
/// stands the task object on a fixed box of this height (m) and footprint (half sizes, m).
pub const STACK_SUPPORT_HEIGHT: f64 = 0.08;
pub const STACK_SUPPORT_HALF: [f64; 2] = [0.09, 0.09];

/// The randomised parameters of one task instance (all in the robot base frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskInstance {
    pub kind: TaskKind,
    pub seed: u64,
    /// Task object (or fixture) position on the table: x, y (m).
    pub xy: [f64; 2],
    /// Its yaw about the table normal (rad).
    pub yaw: f64,
    /// Initial articulation (door/lid angle in rad, rack slide in m) where the task has one.
    pub initial_joint: f64,
    /// Object variant (colour/size swap), 0-based.
    pub variant: usize,
    /// Distractor objects (x, y, kind index).
    pub distractors: Vec<[f64; 3]>,
    /// Height (m) of the box the task object stands on ([`TaskInstance::stacked`]); 0 on the table.
    #[serde(default)]
    pub support_height: f64,
}

/// Progress the success check keeps during an episode (wipe: cells erased; light: latched).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskProgress {
    pub erased: Vec<bool>,
    pub light_on: bool,
    /// Max height the object was lifted (m above its start).
    pub max_lift: f64,
}

/// The result of a success check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskCheck {
    pub success: bool,
    /// The criterion's measured value (lift in m, angle in rad, metres outside, erased fraction).
    pub value: f64,
    /// The paper's criterion as text, with the measured value.
    pub detail: String,
}

/// Circles (centre x, y; radius) on the table a distractor's centre must stay out of: 30 cm
/// around the task object, and what a fixture covers or sweeps (bounding radius + 4 cm for the
/// distractor's own size).
fn keep_out(kind: TaskKind, xy: [f64; 2], yaw: f64, initial_joint: f64) -> Vec<([f64; 2], f64)> {
    let mut v = vec![(xy, 0.30)];
    match kind {
        // Cabinet 30×44 cm, and its 44 cm door's sweep about the hinge.
        TaskKind::CloseMicrowave => {
            v.push((xy, 0.31));
            v.push((microwave_hinge_xy(xy, yaw), 0.52));
        }
        // Dishwasher 40×40 cm, and the 34×32 cm rack pulled out along −x by `initial_joint`.
        TaskKind::PushRack => {
            v.push((xy, 0.33));
            v.push(([xy[0] - initial_joint, xy[1]], 0.28));
        }
        _ => {}
    }
    v
}

/// Where the microwave door's hinge stands on the table (x, y) for a cabinet at `xy`, `yaw`.
fn microwave_hinge_xy(xy: [f64; 2], yaw: f64) -> [f64; 2] {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (hx, hy) = (-0.16, 0.22);
    [xy[0] + c * hx - s * hy, xy[1] + s * hx + c * hy]
}

fn object_colour(variant: usize, palette: &[&'static str]) -> &'static str {
    palette[variant % palette.len()]
}

impl TaskInstance {
    /// Draw the task's randomisation for `seed`.
    pub fn new(kind: TaskKind, seed: u64) -> Self {
        // Mix the task into the seed so tasks with one seed differ.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (kind as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let (xr, yr, yawr, jr): ([f64; 2], [f64; 2], f64, [f64; 2]) = match kind {
            TaskKind::GraspCan | TaskKind::GraspBeer => ([0.60, 0.78], [-0.15, 0.15], 0.0, [0.0, 0.0]),
            TaskKind::PickUpPhone => ([0.60, 0.75], [-0.12, 0.12], 0.5, [0.0, 0.0]),
            TaskKind::OpenBox => ([0.68, 0.78], [-0.10, 0.10], 0.25, [0.0, 0.0]),
            TaskKind::CloseMicrowave => ([0.78, 0.85], [-0.05, 0.10], 0.15, [1.0, 1.4]),
            TaskKind::PushRack => ([0.88, 0.92], [-0.08, 0.08], 0.0, [0.12, 0.20]),
            TaskKind::WipeMarker => ([0.60, 0.75], [-0.12, 0.12], 0.0, [0.0, 0.0]),
            TaskKind::TurnOnLight => ([0.60, 0.78], [-0.15, 0.15], 0.5, [0.0, 0.0]),
        };
        let xy = [rng.random_range(xr[0]..=xr[1]), rng.random_range(yr[0]..=yr[1])];
        let yaw = if yawr > 0.0 { rng.random_range(-yawr..=yawr) } else { 0.0 };
        let initial_joint = if jr[1] > jr[0] { rng.random_range(jr[0]..=jr[1]) } else { jr[0] };
        let variant = rng.random_range(0..3);
        let mut distractors = Vec::new();
        if rng.random_bool(0.5) {
            let n = rng.random_range(1..=3);
            let mut tries = 0;
            while distractors.len() < n && tries < 100 {
                tries += 1;
                let d = [rng.random_range(0.45..1.0), rng.random_range(-0.45..0.45), rng.random_range(0..3) as f64];
                // Keep distractors clear of the task's working area (a distractor placed in a
                // fixture, a door's sweep or a pulled-out rack gets shoved by the solver).
                let far = keep_out(kind, xy, yaw, initial_joint)
                    .iter()
                    .all(|(c, r)| (d[0] - c[0]).hypot(d[1] - c[1]) > *r);
                if far && distractors.iter().all(|o: &[f64; 3]| (o[0] - d[0]).hypot(o[1] - d[1]) > 0.12) {
                    distractors.push(d);
                }
            }
        }
        Self { kind, seed, xy, yaw, initial_joint, variant, distractors, support_height: 0.0 }
    }

    /// The same scene with the task object on top of another object (a fixed box
    /// [`STACK_SUPPORT_HEIGHT`] high): the paper's hard spatial generalisation, where the
    /// demonstrations had it on the table. Only the free objects of the grasp tasks can stand on
    /// one; the fixtures and the marker spot cannot.
    pub fn stacked(mut self) -> Result<Self, SimError> {
        if !self.is_grasp() {
            return Err(SimError::Task {
                task: self.kind.name().into(),
                msg: format!(
                    "no stacked scene: only the grasp tasks' objects stand on another object ({})",
                    TaskKind::ALL.iter().filter(|k| k.is_grasp()).map(|k| k.name()).collect::<Vec<_>>().join(", ")
                ),
            });
        }
        self.support_height = STACK_SUPPORT_HEIGHT;
        Ok(self)
    }

    /// Whether the task object stands on another object ([`TaskInstance::stacked`]).
    pub fn is_stacked(&self) -> bool {
        self.support_height > 0.0
    }

    /// Height of the surface the task object stands on: the table top, or the support's top.
    fn object_floor_z(&self) -> f64 {
        TABLE_TOP_Z + self.support_height
    }

    /// Name of the task's main body (for poses in reports).
    pub fn object_body(&self) -> &'static str {
        match self.kind {
            TaskKind::GraspCan => "can",
            TaskKind::GraspBeer => "beer",
            TaskKind::PickUpPhone => "phone",
            TaskKind::OpenBox => "box_lid",
            TaskKind::CloseMicrowave => "microwave_door",
            TaskKind::PushRack => "rack",
            TaskKind::WipeMarker => "marker_spot",
            TaskKind::TurnOnLight => "light_button",
        }
    }

    /// Articulated joint of the task, if any.
    pub fn task_joint(&self) -> Option<&'static str> {
        match self.kind {
            TaskKind::OpenBox => Some("box_hinge"),
            TaskKind::CloseMicrowave => Some("microwave_hinge"),
            TaskKind::PushRack => Some("rack_slide"),
            TaskKind::TurnOnLight => Some("light_press"),
            _ => None,
        }
    }

    /// Whether the task's object is free and must be held (a drop can happen).
    pub fn is_grasp(&self) -> bool {
        self.kind.is_grasp()
    }

    /// Where the wipe task's ink cells are (world frame), row-major.
    pub fn wipe_cells(&self) -> Vec<[f64; 2]> {
        let [nx, ny] = WIPE_CELLS;
        let mut v = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                v.push([
                    self.xy[0] + (i as f64 - (nx as f64 - 1.0) / 2.0) * WIPE_CELL,
                    self.xy[1] + (j as f64 - (ny as f64 - 1.0) / 2.0) * WIPE_CELL,
                ]);
            }
        }
        v
    }

    /// The task's scene pieces.
    pub fn scene(&self) -> SceneXml {
        let z0 = TABLE_TOP_Z;
        // The grasp objects stand on the support when stacked; fixtures stay on the table.
        let zs = self.object_floor_z();
        let [x, y] = self.xy;
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw);
        let quat = format!("{} {} {} {}", q.w, q.i, q.j, q.k);
        let mut bodies = String::new();
        let mut assets = String::new();
        match self.kind {
            TaskKind::GraspCan => {
                let c = object_colour(self.variant, &["0.8 0.1 0.1 1", "0.1 0.4 0.8 1", "0.85 0.85 0.85 1"]);
                bodies.push_str(&format!(
                    r#"<body name="can" pos="{x} {y} {zc}"><freejoint name="can_free"/>
  <geom name="can_geom" type="cylinder" size="0.033 0.061" rgba="{c}" mass="0.35" friction="1.2 0.01 0.001" condim="4"/>
  <geom name="can_top" type="cylinder" pos="0 0 0.0605" size="0.028 0.001" rgba="0.7 0.7 0.7 1" contype="0" conaffinity="0" mass="0.001"/>
</body>
"#,
                    zc = zs + 0.061
                ));
            }
            TaskKind::GraspBeer => {
                let c = object_colour(self.variant, &["0.35 0.2 0.05 1", "0.1 0.45 0.15 1", "0.6 0.45 0.1 1"]);
                bodies.push_str(&format!(
                    r#"<body name="beer" pos="{x} {y} {zc}"><freejoint name="beer_free"/>
  <geom name="beer_geom" type="cylinder" size="0.031 0.075" rgba="{c}" mass="0.45" friction="1.2 0.01 0.001" condim="4"/>
  <geom name="beer_shoulder" type="cylinder" pos="0 0 0.085" size="0.022 0.012" rgba="{c}" mass="0.02"/>
  <geom name="beer_neck" type="cylinder" pos="0 0 0.12" size="0.013 0.025" rgba="{c}" mass="0.02"/>
  <geom name="beer_label" type="cylinder" pos="0 0 0" size="0.0315 0.03" rgba="0.9 0.85 0.7 1" contype="0" conaffinity="0" mass="0.001"/>
</body>
"#,
                    zc = zs + 0.075
                ));
            }
            TaskKind::PickUpPhone => {
                let c = object_colour(self.variant, &["0.08 0.08 0.1 1", "0.85 0.85 0.9 1", "0.2 0.25 0.5 1"]);
                bodies.push_str(&format!(
                    r#"<body name="phone" pos="{x} {y} {zc}" quat="{quat}"><freejoint name="phone_free"/>
  <geom name="phone_geom" type="box" size="0.036 0.075 0.009" rgba="{c}" mass="0.18" friction="1.5 0.01 0.001" condim="4"/>
  <geom name="phone_screen" type="box" pos="0 0 0.0091" size="0.032 0.068 0.0002" rgba="0.05 0.1 0.2 1" contype="0" conaffinity="0" mass="0.001"/>
</body>
"#,
                    zc = zs + 0.009
                ));
            }
            TaskKind::OpenBox => {
                // A 20×14×8 cm box, hinge along its back edge (+x side), a tab on the front edge.
                let c = object_colour(self.variant, &["0.7 0.5 0.3 1", "0.3 0.5 0.7 1", "0.8 0.75 0.6 1"]);
                bodies.push_str(&format!(
                    r#"<body name="box" pos="{x} {y} {z0}" quat="{quat}">
  <geom name="box_bottom" type="box" pos="0 0 0.003" size="0.07 0.10 0.003" rgba="{c}"/>
  <geom name="box_front" type="box" pos="-0.067 0 0.04" size="0.003 0.10 0.04" rgba="{c}"/>
  <geom name="box_back" type="box" pos="0.067 0 0.04" size="0.003 0.10 0.04" rgba="{c}"/>
  <geom name="box_left" type="box" pos="0 0.097 0.04" size="0.07 0.003 0.04" rgba="{c}"/>
  <geom name="box_right" type="box" pos="0 -0.097 0.04" size="0.07 0.003 0.04" rgba="{c}"/>
  <body name="box_lid" pos="0.07 0 0.083">
    <joint name="box_hinge" type="hinge" axis="0 1 0" range="0 2.2" damping="0.05"/>
    <geom name="box_lid_geom" type="box" pos="-0.07 0 0" size="0.072 0.102 0.003" rgba="{c}" mass="0.08"/>
    <geom name="box_tab" type="box" pos="-0.155 0 0" size="0.015 0.03 0.003" rgba="0.9 0.9 0.9 1" mass="0.005"/>
  </body>
</body>
"#
                ));
            }
            TaskKind::CloseMicrowave => {
                // Cabinet 30×44×26 cm with its opening towards the robot (−x); door hinged on its
                // left edge (+y side, vertical axis), opened by `initial_joint`.
                let c = object_colour(self.variant, &["0.85 0.85 0.85 1", "0.2 0.2 0.2 1", "0.75 0.2 0.2 1"]);
                bodies.push_str(&format!(
                    r#"<body name="microwave" pos="{x} {y} {z0}" quat="{quat}">
  <geom name="mw_bottom" type="box" pos="0 0 0.01" size="0.15 0.22 0.01" rgba="{c}"/>
  <geom name="mw_top" type="box" pos="0 0 0.25" size="0.15 0.22 0.01" rgba="{c}"/>
  <geom name="mw_back" type="box" pos="0.14 0 0.13" size="0.01 0.22 0.12" rgba="{c}"/>
  <geom name="mw_left" type="box" pos="0 0.21 0.13" size="0.15 0.01 0.12" rgba="{c}"/>
  <geom name="mw_right" type="box" pos="0 -0.21 0.13" size="0.15 0.01 0.12" rgba="{c}"/>
  <geom name="mw_cavity" type="box" pos="0.02 0 0.13" size="0.1 0.18 0.1" rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
  <body name="microwave_door" pos="-0.16 0.22 0.13">
    <joint name="microwave_hinge" type="hinge" axis="0 0 1" range="-1.6 0" damping="0.3" frictionloss="0.02"/>
    <geom name="mw_door_geom" type="box" pos="0 -0.22 0" size="0.01 0.22 0.13" rgba="0.15 0.15 0.15 0.9" mass="0.6"/>
    <geom name="mw_handle" type="box" pos="-0.02 -0.40 0" size="0.01 0.01 0.08" rgba="0.6 0.6 0.6 1" mass="0.02"/>
  </body>
</body>
"#
                ));
            }
            TaskKind::PushRack => {
                // Dishwasher cavity facing the robot, 42 cm tall like a real one's lower-rack
                // space (a 20 cm one stopped the hand before the rack was in); the rack slides
                // along −x out of it.
                let c = object_colour(self.variant, &["0.75 0.75 0.78 1", "0.3 0.3 0.32 1", "0.9 0.9 0.9 1"]);
                bodies.push_str(&format!(
                    r#"<body name="dishwasher" pos="{x} {y} {z0}">
  <geom name="dw_bottom" type="box" pos="0 0 0.005" size="0.2 0.2 0.005" rgba="{c}"/>
  <geom name="dw_top" type="box" pos="0 0 0.42" size="0.2 0.2 0.01" rgba="{c}"/>
  <geom name="dw_back" type="box" pos="0.19 0 0.21" size="0.01 0.2 0.21" rgba="{c}"/>
  <geom name="dw_left" type="box" pos="0 0.19 0.21" size="0.2 0.01 0.21" rgba="{c}"/>
  <geom name="dw_right" type="box" pos="0 -0.19 0.21" size="0.2 0.01 0.21" rgba="{c}"/>
  <body name="rack" pos="0 0 0.03">
    <joint name="rack_slide" type="slide" axis="-1 0 0" range="0 0.3" damping="4" frictionloss="0.5"/>
    <geom name="rack_base" type="box" pos="0 0 0" size="0.17 0.16 0.005" rgba="0.5 0.5 0.55 1" mass="0.8"/>
    <geom name="rack_front" type="box" pos="-0.17 0 0.035" size="0.006 0.16 0.035" rgba="0.5 0.5 0.55 1" mass="0.1"/>
    <geom name="rack_rear" type="box" pos="0.17 0 0.035" size="0.006 0.16 0.035" rgba="0.5 0.5 0.55 1" mass="0.1"/>
  </body>
</body>
"#
                ));
            }
            TaskKind::WipeMarker => {
                let c = object_colour(self.variant, &["0.1 0.1 0.8 1", "0.05 0.05 0.05 1", "0.8 0.1 0.1 1"]);
                bodies.push_str(&format!("<body name=\"marker_spot\" pos=\"{x} {y} {}\">\n", z0 + 0.0005));
                for (i, [cx, cy]) in self.wipe_cells().iter().enumerate() {
                    bodies.push_str(&format!(
                        "  <geom name=\"ink{i}\" type=\"box\" pos=\"{} {} 0\" size=\"{h} {h} 0.0005\" rgba=\"{c}\" contype=\"0\" conaffinity=\"0\"/>\n",
                        cx - x,
                        cy - y,
                        h = WIPE_CELL / 2.0
                    ));
                }
                bodies.push_str("</body>\n");
            }
            TaskKind::TurnOnLight => {
                let c = object_colour(self.variant, &["0.95 0.95 0.9 1", "0.3 0.3 0.3 1", "0.9 0.8 0.5 1"]);
                bodies.push_str(&format!(
                    r#"<body name="light_switch" pos="{x} {y} {z0}" quat="{quat}">
  <geom name="switch_base" type="box" pos="0 0 0.02" size="0.05 0.05 0.02" rgba="{c}"/>
  <body name="light_button" pos="0 0 0.05">
    <joint name="light_press" type="slide" axis="0 0 -1" range="0 0.012" stiffness="150" springref="0" damping="2"/>
    <geom name="light_button_geom" type="box" size="0.02 0.02 0.01" rgba="0.9 0.2 0.1 1" mass="0.02"/>
  </body>
  <geom name="light_bulb" type="sphere" pos="0.03 0.03 0.06" size="0.012" rgba="0.9 0.9 0.5 0.6" contype="0" conaffinity="0"/>
</body>
"#
                ));
            }
        }
        if self.is_stacked() {
            // A fixed box (no joint: it stays put when the gripper brushes it), yawed with the object.
            let [hx, hy] = STACK_SUPPORT_HALF;
            let hz = self.support_height / 2.0;
            bodies.push_str(&format!(
                "<body name=\"support\" pos=\"{x} {y} {}\" quat=\"{quat}\"><geom name=\"support_geom\" type=\"box\" size=\"{hx} {hy} {hz}\" rgba=\"0.55 0.35 0.45 1\" friction=\"1 0.005 0.0001\"/></body>\n",
                z0 + hz
            ));
        }
        for (i, d) in self.distractors.iter().enumerate() {
            let geom = match d[2] as usize {
                0 => "type=\"box\" size=\"0.03 0.04 0.03\" rgba=\"0.2 0.6 0.3 1\"",
                1 => "type=\"cylinder\" size=\"0.035 0.05\" rgba=\"0.8 0.6 0.1 1\"",
                _ => "type=\"sphere\" size=\"0.03\" rgba=\"0.5 0.2 0.6 1\"",
            };
            let h = match d[2] as usize {
                0 => 0.03,
                1 => 0.05,
                _ => 0.03,
            };
            bodies.push_str(&format!(
                "<body name=\"distractor{i}\" pos=\"{} {} {}\"><freejoint/><geom name=\"distractor{i}_geom\" {geom} mass=\"0.2\"/></body>\n",
                d[0],
                d[1],
                z0 + h
            ));
        }
        assets.push_str("");
        SceneXml { assets, bodies, ..Default::default() }
    }

    /// Compile the task's world, set its initial articulation and let it settle.
    pub fn build_world(&self) -> Result<World, SimError> {
        let mut w = World::new(&self.scene())?;
        if let Some(j) = self.task_joint() {
            let jid = w.joint_id(j)?;
            let adr = w.model.jnt_qposadr()[jid] as usize;
            let v = match self.kind {
                TaskKind::CloseMicrowave => -self.initial_joint,
                _ => self.initial_joint,
            };
            w.data.qpos_mut()[adr] = v;
        }
        w.teleport_arm(READY_QPOS);
        w.step_n(100); // objects settle on the table
        w.steps = 0;
        Ok(w)
    }

    /// Start-of-episode state the success check compares against.
    pub fn start_progress(&self, w: &World) -> TaskProgress {
        let _ = w;
        let cells = if self.kind == TaskKind::WipeMarker { WIPE_CELLS[0] * WIPE_CELLS[1] } else { 0 };
        TaskProgress { erased: vec![false; cells], light_on: false, max_lift: 0.0 }
    }

    /// Update the progress after a physics step (erased cells from contact, latches, lift).
    pub fn update_progress(&self, w: &World, p: &mut TaskProgress, start_z: f64) {
        match self.kind {
            TaskKind::WipeMarker => {
                let Ok(table) = w.geom_id("table_top") else { return };
                let cells = self.wipe_cells();
                for c in w.data.contacts() {
                    let (g1, g2) = (c.geom1 as usize, c.geom2 as usize);
                    let other = if g1 == table { g2 } else if g2 == table { g1 } else { continue };
                    if !w.is_robot_body(w.geom_body(other)) {
                        continue;
                    }
                    // Contact point on the table: erases the cells within half a cell + 5 mm.
                    for (i, cell) in cells.iter().enumerate() {
                        if (c.pos[0] - cell[0]).abs() < WIPE_CELL && (c.pos[1] - cell[1]).abs() < WIPE_CELL {
                            p.erased[i] = true;
                        }
                    }
                }
            }
            TaskKind::TurnOnLight => {
                if let Ok(j) = w.joint_id("light_press") {
                    if w.joint_qpos(j) > 0.006 {
                        p.light_on = true;
                    }
                }
            }
            _ if self.is_grasp() => {
                if let Ok(b) = w.body_id(self.object_body()) {
                    p.max_lift = p.max_lift.max(w.body_pose(b).translation.z - start_z);
                }
            }
            _ => {}
        }
    }

    /// The paper's success criterion at the end of an episode.
    pub fn evaluate(&self, w: &World, p: &TaskProgress) -> TaskCheck {
        let joint = |name: &str| w.joint_id(name).map(|j| w.joint_qpos(j)).unwrap_or(f64::NAN);
        match self.kind {
            TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone => {
                let (lift, held) = match w.body_id(self.object_body()) {
                    Ok(b) => (w.body_pose(b).translation.z - self.rest_z(), held_between_fingers(w, b)),
                    Err(_) => (f64::NAN, false),
                };
                TaskCheck {
                    success: lift > 0.05 && held,
                    value: lift,
                    detail: format!(
                        "object lifted {:.3} m (> 0.05 m) and held between both fingers: {held}",
                        lift
                    ),
                }
            }
            TaskKind::OpenBox => {
                let a = joint("box_hinge");
                TaskCheck {
                    success: a > 0.5,
                    value: a,
                    detail: format!("lid open {:.1}° (> 28.6°, partially open counts)", a.to_degrees()),
                }
            }
            TaskKind::CloseMicrowave => {
                let a = -joint("microwave_hinge");
                TaskCheck {
                    success: a < 0.05,
                    value: a,
                    detail: format!("door open {:.1}° (fully closed: < 2.9°)", a.to_degrees()),
                }
            }
            TaskKind::PushRack => {
                let out = joint("rack_slide");
                TaskCheck { success: out <= 0.05, value: out, detail: format!("rack {:.3} m outside (≤ 0.05 m)", out) }
            }
            TaskKind::WipeMarker => {
                let n = p.erased.len().max(1);
                let f = p.erased.iter().filter(|e| **e).count() as f64 / n as f64;
                // Where the ink is left, so a failed wipe says which side it missed.
                let rows: Vec<String> = p.erased.chunks(WIPE_CELLS[0]).map(|r| r.iter().map(|&e| if e { '.' } else { '#' }).collect()).collect();
                TaskCheck { success: f > 0.8, value: f, detail: format!("{:.0}% of the spot erased (> 80%); ink left, rows along +y, cells along +x ('#': ink): {}", f * 100.0, rows.join("/")) }
            }
            TaskKind::TurnOnLight => TaskCheck {
                success: p.light_on,
                value: joint("light_press"),
                detail: format!("switch pressed (latched on): {}", p.light_on),
            },
        }
    }

    /// Resting height of the task object's origin.
    pub fn rest_z(&self) -> f64 {
        self.object_floor_z()
            + match self.kind {
                TaskKind::GraspCan => 0.061,
                TaskKind::GraspBeer => 0.075,
                TaskKind::PickUpPhone => 0.009,
                _ => 0.0,
            }
    }

    /// The scripted oracle: gripper waypoints computed from the scene's ground truth.
    pub fn oracle_waypoints(&self, w: &World) -> Vec<Waypoint> {
        let down = gripper_down(w);
        let [x, y] = self.xy;
        let z0 = TABLE_TOP_Z;
        let yaw = self.yaw;
        let at = |p: [f64; 3], yaw: f64, grip: f64, dur: f64| Waypoint { pose: pose(p, yaw, &down), gripper: grip, duration: dur };
        let mut v = Vec::new();
        match self.kind {
            TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone => {
                let z0 = self.object_floor_z();
                let (gz, yaw) = match self.kind {
                    TaskKind::GraspCan => (z0 + 0.07, 0.0),
                    // High on the body, the pads' upper half on the shoulder: the hand then
                    // clears the neck's top (z0 + 0.22), and the inner finger links (which squirt
                    // a 26 mm neck out sideways) stay off the neck. 10/10 seeds at 0.150–0.155,
                    // none at 0.165 (the hand meets the neck).
                    TaskKind::GraspBeer => (z0 + 0.152, 0.0),
                    _ => (z0 + 0.012, yaw),
                };
                v.push(at([x, y, gz + 0.15], yaw, 0.0, 1.5));
                v.push(at([x, y, gz], yaw, 0.0, 1.2));
                v.push(at([x, y, gz], yaw, 1.0, 0.8));
                v.push(at([x, y, gz + 0.15], yaw, 1.0, 1.2));
                v.push(at([x, y, gz + 0.15], yaw, 1.0, 0.5));
            }
            TaskKind::OpenBox => {
                // Pinch the tab's two side edges with the closing axis parallel to the hinge
                // (yaw − 90°; + 90° would turn j6 past its limit), then carry the pinch along the tab's arc about the hinge: the tab
                // pivots between the parallel pads, so the wrist keeps its orientation.
                let r = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw);
                let hinge = Vector3::new(x, y, z0 + 0.083) + r * Vector3::new(0.07, 0.0, 0.0);
                // Pads pinching the 6 cm tab sit ~1 cm behind the TCP and end ~7 mm past it: the
                // TCP at the tab's height leaves little finger below the tab to hit the lid.
                let tab = |a: f64| {
                    let l = BOX_TAB_FROM_HINGE;
                    let p = hinge + r * Vector3::new(-l * a.cos(), 0.0, l * a.sin());
                    [p.x, p.y, p.z]
                };
                let gy = yaw - std::f64::consts::FRAC_PI_2;
                let s0 = tab(0.0);
                v.push(at([s0[0], s0[1], s0[2] + 0.15], gy, 0.0, 1.5));
                v.push(at(s0, gy, 0.0, 1.0));
                v.push(at(s0, gy, 1.0, 0.8));
                let n = 10;
                for k in 1..=n {
                    v.push(at(tab(BOX_OPEN_TARGET * k as f64 / n as f64), gy, 1.0, 0.3));
                }
                // Past upright the lid falls open onto its stop: let go and back off upwards.
                let e = tab(BOX_OPEN_TARGET);
                v.push(at(e, gy, 0.0, 0.5));
                v.push(at([e[0] - 0.05, e[1], e[2] + 0.08], gy, 0.0, 0.8));
            }
            TaskKind::CloseMicrowave => {
                // Sweep the closed fingertips along the door's closing arc on its outer face
                // (the side it opened towards), above the handle's height, until it shuts.
                let r = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw);
                let hinge = Vector3::new(x, y, z0) + r * Vector3::new(-0.16, 0.22, 0.0);
                // High on the door: the hand then clears the door's top edge (z0 + 0.26).
                let pz = z0 + 0.22;
                let push = |a: f64, off: f64| {
                    // Door opened by a: its width direction from the hinge and its outer normal.
                    let dir = r * Vector3::new(-(a.sin()), -(a.cos()), 0.0);
                    let normal = r * Vector3::new(-(a.cos()), a.sin(), 0.0);
                    let p = hinge + dir * MICROWAVE_PUSH_RADIUS + normal * off;
                    [p.x, p.y, pz]
                };
                let a0 = self.initial_joint;
                let s = push(a0, 0.06);
                // Via a point out over the table: the straight line from the ready pose to a
                // wide-open door's face passes by the base and folds the arm onto itself.
                v.push(at([0.55, 0.0, pz + 0.15], yaw, 1.0, 1.2));
                v.push(at([s[0], s[1], pz + 0.12], yaw, 1.0, 1.2));
                v.push(at(s, yaw, 1.0, 1.0));
                let n = 12;
                // 4 cm off the door's mid-plane: with the closing axis near the door's normal the
                // outer finger links (4 cm out from the TCP) are what touches it.
                for k in 1..=n {
                    // Slightly past closed: the door stops at its limit, the fingers stay on it.
                    let a = a0 + (-MICROWAVE_OVERSHOOT - a0) * k as f64 / n as f64;
                    v.push(at(push(a, 0.04), yaw, 1.0, 0.3));
                }
                v.push(at(push(-MICROWAVE_OVERSHOOT, 0.04), yaw, 1.0, 0.4));
                let e = push(0.0, 0.08);
                v.push(at(e, yaw, 1.0, 0.6));
                v.push(at([e[0], e[1], e[2] + 0.1], yaw, 1.0, 0.6));
            }
            TaskKind::PushRack => {
                // Push the rack's front wall with the closed fingertips' narrow side (closing
                // axis across the push, so the knuckles are not ahead of the tips) until it is
                // 1 cm from its stop.
                let gy = -std::f64::consts::FRAC_PI_2;
                let out = self.initial_joint;
                let face = |slide: f64| x - 0.176 - slide - 0.011; // TCP with the tips on the wall
                let pz = z0 + 0.06;
                v.push(at([face(out) - 0.05, y, pz + 0.12], gy, 1.0, 1.5));
                v.push(at([face(out) - 0.02, y, pz], gy, 1.0, 1.0));
                let n = 8;
                for k in 1..=n {
                    let s = out + (RACK_PUSH_TARGET - out) * k as f64 / n as f64;
                    v.push(at([face(s), y, pz], gy, 1.0, 0.35));
                }
                v.push(at([face(RACK_PUSH_TARGET) - 0.06, y, pz + 0.05], gy, 1.0, 0.8));
            }
            TaskKind::WipeMarker => {
                // Raster the closed fingertips over the spot in light contact with the table.
                let cells = self.wipe_cells();
                // Past the spot by 2 cm: the fingertips lag behind the wrist while they drag.
                let (minx, maxx) = (cells[0][0] - 0.01, cells[WIPE_CELLS[0] - 1][0] + 0.02);
                let ys: Vec<f64> = (0..WIPE_CELLS[1]).step_by(1).map(|j| cells[j * WIPE_CELLS[0]][1]).collect();
                // Fingertips 0.5 mm into the table: deeper presses drag hard enough to stall the
                // wrist (10/10 seeds from 0.017 to 0.018).
                let pz = z0 + 0.0175;
                // Approach high: a low swing from the ready pose brings the elbow onto the table.
                v.push(at([minx, ys[0], z0 + 0.2], -std::f64::consts::FRAC_PI_2, 1.0, 1.5));
                v.push(at([minx, ys[0], pz], -std::f64::consts::FRAC_PI_2, 1.0, 0.8));
                for (j, yy) in ys.iter().enumerate() {
                    let (a, b) = if j % 2 == 0 { (minx, maxx) } else { (maxx, minx) };
                    v.push(at([a, *yy, pz], -std::f64::consts::FRAC_PI_2, 1.0, 0.25));
                    v.push(at([b, *yy, pz], -std::f64::consts::FRAC_PI_2, 1.0, 0.6));
                }
                v.push(at([maxx, *ys.last().unwrap_or(&y), pz + 0.1], -std::f64::consts::FRAC_PI_2, 1.0, 0.8));
            }
            TaskKind::TurnOnLight => {
                let top = z0 + 0.06;
                v.push(at([x, y, top + 0.12], yaw, 1.0, 1.5));
                v.push(at([x, y, top + 0.025], yaw, 1.0, 0.8));
                // Closed fingertips reach 18 mm past the TCP: this presses the button to its
                // 12 mm stop (latching needs 6 mm), and dwells there.
                v.push(at([x, y, top + 0.004], yaw, 1.0, 0.6));
                v.push(at([x, y, top + 0.004], yaw, 1.0, 0.4));
                v.push(at([x, y, top + 0.12], yaw, 1.0, 0.8));
            }
        }
        v
    }
}

/// Whether `body` touches a link of the 2F-85's left finger and one of its right finger (held in
/// the gripper, not resting on a fingertip or pinned against the arm).
pub fn held_between_fingers(w: &World, body: usize) -> bool {
    let side = |g: usize| {
        let b = w.geom_body(g);
        let name = w.model.id_to_name(mujoco_rs::mujoco_c::mjtObj::mjOBJ_BODY, b as i32).unwrap_or("");
        // Finger and knuckle bodies only: the Sawyer's own links are named right_l0…right_l6.
        if !(name.contains("finger") || name.contains("knuckle")) || !w.is_robot_body(b) {
            None
        } else if name.starts_with("left_") {
            Some(0)
        } else if name.starts_with("right_") {
            Some(1)
        } else {
            None
        }
    };
    let mut touch = [false; 2];
    for (g1, g2, _) in w.contact_pairs() {
        let other = if w.geom_body(g1) == body { g2 } else if w.geom_body(g2) == body { g1 } else { continue };
        if let Some(s) = side(other) {
            touch[s] = true;
        }
    }
    touch[0] && touch[1]
}

/// One gripper waypoint of a scripted plan (base frame), reached in `duration` seconds.
#[derive(Debug, Clone)]
pub struct Waypoint {
    pub pose: Isometry3<f64>,
    /// 0 = open, 1 = closed.
    pub gripper: f64,
    pub duration: f64,
}

/// The TCP orientation with the fingers pointing down (the ready pose's wrist, un-swung).
pub fn gripper_down(w: &World) -> UnitQuaternion<f64> {
    w.tcp_pose_at(crate::robot::HOME_QPOS).rotation
}

fn pose(p: [f64; 3], yaw: f64, down: &UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * down,
    )
}


#[cfg(test)]
mod tests {
    use super::*;

    fn set_joint(w: &mut World, name: &str, v: f64) {
        let j = w.joint_id(name).unwrap();
        let adr = w.model.jnt_qposadr()[j] as usize;
        w.data.qpos_mut()[adr] = v;
        w.data.forward();
    }

    /// The lid's hinge opens upwards for positive angles (the oracle and the check rely on it;
    /// a reversed axis once made the lid unopenable within its range).
    #[test]
    fn box_lid_opens_upwards_and_the_check_follows_it() {
        let t = TaskInstance::new(TaskKind::OpenBox, 1);
        let mut w = t.build_world().unwrap();
        let tab = w.geom_id("box_tab").unwrap();
        let z0 = w.geom_pos(tab).z;
        assert!(!t.evaluate(&w, &t.start_progress(&w)).success);
        set_joint(&mut w, "box_hinge", 0.8);
        assert!(w.geom_pos(tab).z > z0 + 0.08, "tab at {} (closed {z0})", w.geom_pos(tab).z);
        assert!(t.evaluate(&w, &t.start_progress(&w)).success);
    }

    /// The microwave door starts open towards the robot (−x), and only a shut door passes.
    #[test]
    fn microwave_door_opens_towards_the_robot_and_must_shut() {
        let t = TaskInstance::new(TaskKind::CloseMicrowave, 2);
        let mut w = t.build_world().unwrap();
        let handle = w.geom_id("mw_handle").unwrap();
        let hinge = microwave_hinge_xy(t.xy, t.yaw);
        assert!(w.geom_pos(handle).x < hinge[0] - 0.2, "open door's handle at {}", w.geom_pos(handle));
        assert!(!t.evaluate(&w, &t.start_progress(&w)).success);
        set_joint(&mut w, "microwave_hinge", -0.1);
        assert!(!t.evaluate(&w, &t.start_progress(&w)).success, "5.7° open is not closed");
        set_joint(&mut w, "microwave_hinge", 0.0);
        assert!(t.evaluate(&w, &t.start_progress(&w)).success);
    }

    /// A wipe's check names where the ink is left: rows along +y, '#' where a cell still has it.
    #[test]
    fn a_wipe_check_maps_the_ink_left() {
        let t = TaskInstance::new(TaskKind::WipeMarker, 2);
        let w = t.build_world().unwrap();
        let mut p = t.start_progress(&w);
        // Everything erased but the last three columns (+x).
        for (i, e) in p.erased.iter_mut().enumerate() {
            *e = i % WIPE_CELLS[0] < WIPE_CELLS[0] - 3;
        }
        let check = t.evaluate(&w, &p);
        assert!(!check.success && (check.value - 0.7).abs() < 1e-9, "{check:?}");
        let rows = vec![".......###"; WIPE_CELLS[1]].join("/");
        assert!(check.detail.ends_with(&rows), "{}", check.detail);
    }

    /// Distractors never land in a fixture, a door's sweep or on the pulled-out rack.
    #[test]
    fn distractors_stay_out_of_the_working_area() {
        let mut seen = 0;
        for kind in TaskKind::ALL {
            for seed in 0..40 {
                let t = TaskInstance::new(kind, seed);
                for d in &t.distractors {
                    seen += 1;
                    for (c, r) in keep_out(kind, t.xy, t.yaw, t.initial_joint) {
                        assert!((d[0] - c[0]).hypot(d[1] - c[1]) > r, "{kind} seed {seed}: distractor {d:?} within {r} of {c:?}");
                    }
                }
            }
        }
        assert!(seen > 100, "distractors appear in about half the seeds ({seen} seen)");
    }

    /// Half the seeds have distractors, and variants cover all three swaps.
    #[test]
    fn randomisation_covers_distractors_and_swaps() {
        let ts: Vec<TaskInstance> = (0..40).map(|s| TaskInstance::new(TaskKind::GraspCan, s)).collect();
        let with = ts.iter().filter(|t| !t.distractors.is_empty()).count();
        assert!((10..=30).contains(&with), "{with}/40 seeds have distractors");
        for v in 0..3 {
            assert!(ts.iter().any(|t| t.variant == v), "variant {v} never drawn");
        }
    }
}
