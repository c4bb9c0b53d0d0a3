//! Motion planning for the Sawyer: inverse kinematics along a grip-site pose trajectory and
//! time parameterisation of the resulting joint path.
//!
//! **IK** is damped least squares on `k`'s Jacobian (shifted to the grip site), clamped to the
//! URDF limits, with a null-space pull towards the previous waypoint's solution. `k`'s own
//! `JacobianIkSolver` takes undamped pseudo-inverse steps and has no notion of "stay near this
//! configuration", which a trajectory needs; its FK and Jacobian are used as they are.
//! Along a trajectory each waypoint is warm-started from the previous solution; a solution that
//! jumps more than `max_joint_jump` in any joint (a switch to another joint-space branch) is
//! rejected and restarts (first near the previous solution, then uniformly random, seeded) look
//! for a continuous one. A waypoint that finds none is recorded as failed; [`crate::safety`]
//! turns that into an error before anything moves.
//!
//! **Timing**: a C¹ cubic Hermite spline through the waypoints. Segment durations start at the
//! slowest joint's time at its speed limit; waypoint velocities are the averaged neighbouring
//! slopes (zero at the ends and where a joint reverses); segments whose spline exceeds a speed or
//! acceleration limit are stretched until none does (the bounds are computed exactly for cubics).
//!
//! ```
//! use rpx_executor::plan::{IkParams, Planner, TimingLimits};
//! use rpx_executor::sawyer::Sawyer;
//! let arm = Sawyer::load_default().unwrap();
//! let planner = Planner::new(&arm, IkParams::default());
//! let q0 = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
//! let mut target = arm.forward(&q0);
//! target.translation.vector.z -= 0.05;
//! let path = planner.solve_path(&[target], &q0);
//! let q = path.solutions[0].as_ref().unwrap();
//! assert!((arm.forward(q).translation.vector - target.translation.vector).norm() < 1e-3);
//! let timed = rpx_executor::plan::time_parameterise(&[q0, *q], &TimingLimits::from_robot(&arm, 0.5, 1.0)).unwrap();
//! assert!(timed.duration() > 0.0);
//! ```

use crate::sawyer::{Joints, Sawyer, DOF};
use rpx_core::geometry::Plane;
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpx_core::geometry::Pose;

/// How far inside the URDF limits IK keeps every joint, radians.
pub const LIMIT_MARGIN: f64 = 2e-3;

/// IK settings.
#[derive(Debug, Clone, PartialEq)]
pub struct IkParams {
    /// Descent stops when the grip site is this close, metres.
    pub position_tolerance: f64,
    /// … and this close in rotation, radians.
    pub rotation_tolerance: f64,
    /// A solution is accepted this close, metres: descent aims for `position_tolerance`, and
    /// where it stalls a few tenths of a millimetre short (a wipe pose of a 640×480 scene: 0.4–0.5
    /// mm after every restart) the pose is still reached far inside what the 2F-85's grasp and
    /// the arm's joint tracking resolve.
    pub accept_position_tolerance: f64,
    /// … and this close in rotation, radians.
    pub accept_rotation_tolerance: f64,
    /// Damped-least-squares iterations per attempt.
    pub max_iterations: usize,
    /// Damping λ of (J Jᵀ + λ² I); trades accuracy per step for stability near singularities.
    pub damping: f64,
    /// Largest change of any joint in one iteration, radians.
    pub max_step: f64,
    /// Gain of the null-space pull towards the seed configuration.
    pub nullspace_gain: f64,
    /// Attempts from other starting points when the warm start fails.
    pub restarts: usize,
    /// Largest accepted change of any joint between consecutive waypoints, radians.
    pub max_joint_jump: f64,
    /// Seed of the restart generator (equal seeds give equal plans).
    pub seed: u64,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            accept_position_tolerance: 1e-3,
            accept_rotation_tolerance: 1e-2,
            max_iterations: 150,
            damping: 0.02,
            max_step: 0.4,
            nullspace_gain: 0.05,
            restarts: 30,
            max_joint_jump: 0.5,
            seed: 0,
        }
    }
}

/// Why IK produced no usable configuration for a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkFailure {
    #[error("IK did not converge after {attempts} attempts (best: {position_error:.4} m, {rotation_error:.4} rad from the target)")]
    NotConverged { attempts: usize, position_error: f64, rotation_error: f64 },
    #[error("every IK solution found jumps from the previous waypoint (smallest jump {jump:.3} rad in {joint}, limit {limit:.3} rad)")]
    Discontinuous { joint: &'static str, jump: f64, limit: f64 },
}

/// The IK result for each target pose of a trajectory.
#[derive(Debug, Clone)]
pub struct JointPath {
    pub targets: Vec<Pose>,
    pub solutions: Vec<Result<Joints, IkFailure>>,
}

/// IK along trajectories for one robot.
pub struct Planner<'a> {
    robot: &'a Sawyer,
    params: IkParams,
    /// The table and the height the arm's links keep above it ([`Planner::with_clearance`]).
    clearance: Option<(Plane, f64)>,
}

/// Iterations an IK attempt that reached its aim may spend lifting a link in the null space.
const CLEARANCE_ITERATIONS: usize = 40;

struct Attempt {
    q: Joints,
    position_error: f64,
    rotation_error: f64,
}

impl Attempt {
    fn accepted(&self, p: &IkParams) -> bool {
        self.position_error <= p.accept_position_tolerance && self.rotation_error <= p.accept_rotation_tolerance
    }
}

/// The joint that moves most from `a` to `b`, and by how much (rad).
pub(crate) fn max_jump(a: &Joints, b: &Joints) -> (usize, f64) {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).enumerate().fold((0, 0.0), |best, (i, d)| if d > best.1 { (i, d) } else { best })
}

impl<'a> Planner<'a> {
    pub fn new(robot: &'a Sawyer, params: IkParams) -> Self {
        Self { robot, params, clearance: None }
    }

    /// Keep the arm's links `above` metres over `table` where the redundancy allows: once an
    /// attempt reaches its pose, links lower than that ([`crate::safety::link_heights`])
    /// are lifted by motion along the Jacobian's null space (the 7-DoF arm's elbow and wrist
    /// swivel, which leave the grip site where it is). The branch nearest the previous
    /// waypoint often holds the wrist low beside a low side grasp, and no safety check can
    /// then pass; the lift is an exact null-space step (the eigenvector of JᵀJ with the
    /// smallest eigenvalue), the task error it leaks to second order corrected by the next
    /// iterations.
    pub fn with_clearance(mut self, table: Plane, above: f64) -> Self {
        self.clearance = Some((table, above));
        self
    }

    /// How far the links are below the clearance, summed (metres; 0 when clear or unset).
    fn deficit(&self, q: &Joints) -> f64 {
        let Some((table, above)) = self.clearance.as_ref() else { return 0.0 };
        crate::safety::link_heights(self.robot, q, table).iter().map(|h| (above - h).max(0.0)).sum()
    }

    /// A null-space step that lowers [`Planner::deficit`], if a clearance is set, a link is
    /// below it and the null space moves the low links: along the eigenvector of JᵀJ with the
    /// smallest eigenvalue, the deficit's slope by central differences, a step to its linear
    /// zero (at most 0.1 rad). Links the pose itself holds low (the flange beside a level grasp)
    /// do not move along it and do not stop the others from being lifted.
    fn lift_step(&self, q: &Joints, j: &SMatrix<f64, 6, DOF>, deficit: f64) -> Option<SVector<f64, DOF>> {
        if deficit <= 0.0 {
            return None;
        }
        let eig = (j.transpose() * j).symmetric_eigen();
        let k = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map(|(k, _)| k)?;
        let n: SVector<f64, DOF> = eig.eigenvectors.column(k).into_owned();
        let eps = 1e-4;
        let at = |t: f64| {
            let mut v = *q;
            for (x, d) in v.iter_mut().zip(n.iter()) {
                *x += d * t;
            }
            self.deficit(&v)
        };
        let slope = (at(eps) - at(-eps)) / (2.0 * eps);
        if slope.abs() < 1e-3 {
            return None;
        }
        Some(n * (-deficit / slope).clamp(-0.1, 0.1))
    }

    pub fn params(&self) -> &IkParams {
        &self.params
    }

    pub fn robot(&self) -> &'a Sawyer {
        self.robot
    }

    /// `q` clamped to `LIMIT_MARGIN` inside the joint limits: the timed spline through a
    /// waypoint exactly at a limit overshoots it by a hair, which the plan's validation refuses.
    fn inside(&self, q: &Joints) -> Joints {
        let mut out = *q;
        for (v, l) in out.iter_mut().zip(self.robot.limits()) {
            *v = v.clamp(l.lower + LIMIT_MARGIN, l.upper - LIMIT_MARGIN);
        }
        out
    }

    /// Damped least squares from `start`, pulled towards `rest` in the null space.
    fn descend(&self, target: &Pose, start: &Joints, rest: &Joints) -> Attempt {
        let p = &self.params;
        let mut q = self.inside(start);
        let mut best = Attempt { q, position_error: f64::INFINITY, rotation_error: f64::INFINITY };
        let mut lifted = 0;
        let mut lifted_best: Option<(f64, Attempt)> = None;
        let mut last_deficit: Option<f64> = None;
        let mut stalled = 0;
        for _ in 0..p.max_iterations + CLEARANCE_ITERATIONS {
            let (pose, j) = self.robot.forward_with_jacobian(&q);
            let ep = target.translation.vector - pose.translation.vector;
            let er = (target.rotation * pose.rotation.inverse()).scaled_axis();
            let (pe, re) = (ep.norm(), er.norm());
            if pe + re < best.position_error + best.rotation_error {
                best = Attempt { q, position_error: pe, rotation_error: re };
            }
            let reached = pe <= p.position_tolerance && re <= p.rotation_tolerance;
            // Reached: done, unless a link is to be lifted; then null-space lifts, each followed
            // by the task correction of what it leaked, keeping the reached configuration with
            // the smallest deficit.
            if reached {
                let deficit = self.deficit(&q);
                if lifted_best.as_ref().is_none_or(|(d, _)| deficit < *d) {
                    lifted_best = Some((deficit, Attempt { q, position_error: pe, rotation_error: re }));
                }
                // Five lifts in a row that did not lower the deficit by 0.1 mm end the
                // lifting: the low links are held there by the pose, or by a joint limit.
                match last_deficit {
                    Some(d) if deficit >= d - 1e-4 => stalled += 1,
                    _ => stalled = 0,
                }
                let progressing = stalled < 5;
                last_deficit = Some(deficit);
                let lift = if lifted < CLEARANCE_ITERATIONS && progressing { self.lift_step(&q, &j, deficit) } else { None };
                let Some(dq) = lift else {
                    return lifted_best.map(|(_, a)| a).unwrap_or(Attempt { q, position_error: pe, rotation_error: re });
                };
                lifted += 1;
                let mut next = q;
                for (v, d) in next.iter_mut().zip(dq.iter()) {
                    *v += d;
                }
                q = self.inside(&next);
                continue;
            }
            // Bounded task-space error keeps far-away starts from overshooting.
            let ep = if pe > 0.2 { ep * (0.2 / pe) } else { ep };
            let er = if re > 0.5 { er * (0.5 / re) } else { er };
            let e = SVector::<f64, 6>::new(ep.x, ep.y, ep.z, er.x, er.y, er.z);
            // Close to the target: less damping and no null-space pull, whose leak through the
            // damped (inexact) projector would otherwise leave a small steady-state error.
            let near = pe < 5e-3 && re < 5e-2;
            let damping = if near { 0.1 * p.damping } else { p.damping };
            let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * (damping * damping);
            let Some(inv) = jjt.try_inverse() else { break };
            let pinv = j.transpose() * inv;
            let mut dq: SVector<f64, DOF> = pinv * e;
            if !near {
                let pull = SVector::<f64, DOF>::from_iterator(rest.iter().zip(&q).map(|(r, c)| (r - c) * p.nullspace_gain));
                dq += (SMatrix::<f64, DOF, DOF>::identity() - pinv * j) * pull;
            }
            let biggest = dq.amax();
            if biggest > p.max_step {
                dq *= p.max_step / biggest;
            }
            let mut next = q;
            for (v, d) in next.iter_mut().zip(dq.iter()) {
                *v += d;
            }
            q = self.inside(&next);
        }
        lifted_best.map(|(_, a)| a).unwrap_or(best)
    }

    /// Solve one pose from a seed configuration (restarts on failure); no continuity check.
    pub fn solve(&self, target: &Pose, seed: &Joints) -> Result<Joints, IkFailure> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.params.seed);
        let first = self.descend(target, seed, seed);
        if first.accepted(&self.params) {
            return Ok(first.q);
        }
        let mut best = first;
        for _ in 0..self.params.restarts {
            let start = self.random_configuration(&mut rng);
            let a = self.descend(target, &start, &start);
            if a.accepted(&self.params) {
                return Ok(a.q);
            }
            if a.position_error + a.rotation_error < best.position_error + best.rotation_error {
                best = a;
            }
        }
        Err(IkFailure::NotConverged { attempts: self.params.restarts + 1, position_error: best.position_error, rotation_error: best.rotation_error })
    }

    /// Up to `n` distinct IK solutions of `target` (warm from `seed`, then restarts near the
    /// seed and anywhere), nearest to `seed` first (largest joint change).
    pub fn solutions(&self, target: &Pose, seed: &Joints, n: usize) -> Vec<Joints> {
        let p = &self.params;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x5eed);
        let mut out: Vec<Joints> = Vec::new();
        let push = |q: Joints, out: &mut Vec<Joints>| {
            if !out.iter().any(|o| max_jump(o, &q).1 < 0.2) {
                out.push(q);
            }
        };
        let warm = self.descend(target, seed, seed);
        if warm.accepted(p) {
            push(warm.q, &mut out);
        }
        for k in 0..p.restarts.max(n) {
            if out.len() >= n {
                break;
            }
            let start = if k % 2 == 0 {
                let mut s = *seed;
                for v in s.iter_mut() {
                    *v += rng.random_range(-0.8..0.8);
                }
                self.robot.clamp(&s)
            } else {
                self.random_configuration(&mut rng)
            };
            let a = self.descend(target, &start, seed);
            if a.accepted(p) {
                push(a.q, &mut out);
            }
        }
        out.sort_by(|a, b| max_jump(a, seed).1.total_cmp(&max_jump(b, seed).1));
        out
    }

    /// IK for a trajectory reached from `start` by a joint-space move: the first pose's
    /// solutions nearest `start` first ([`Planner::solutions`], at most `candidates`), the
    /// trajectory followed from each with [`Planner::solve_path`] until one has a continuous
    /// solution at every waypoint (else the one that got furthest). Returns the first pose's
    /// configuration and the path (whose first solution is that configuration).
    /// A straight Cartesian approach from an arbitrary start can drive the wrist onto a branch
    /// from which the rest of the trajectory is unreachable without a flip; trying the first
    /// pose's branches avoids that.
    pub fn solve_trajectory(&self, targets: &[Pose], start: &Joints, candidates: usize) -> Result<(Joints, JointPath), IkFailure> {
        self.solve_trajectory_where(targets, start, candidates, |_| true)
    }

    /// [`Planner::solve_trajectory`], where a candidate's path also needs every configuration
    /// to pass `accept` (e.g. the safety checks' table clearance): the 7-DoF arm reaches most
    /// poses with its elbow and wrist on either side, and the nearest branch may hold a link
    /// on the table while another clears it. Without an accepted path, the one that got
    /// furthest (solved and accepted) is returned.
    pub fn solve_trajectory_where(&self, targets: &[Pose], start: &Joints, candidates: usize, accept: impl Fn(&Joints) -> bool) -> Result<(Joints, JointPath), IkFailure> {
        let Some(first) = targets.first() else {
            return Err(IkFailure::NotConverged { attempts: 0, position_error: f64::INFINITY, rotation_error: f64::INFINITY });
        };
        let firsts = self.solutions(first, start, candidates.max(1));
        if firsts.is_empty() {
            return self.solve(first, start).map(|q| (q, self.solve_path(targets, &q)));
        }
        // Each candidate's path is solved only until its first failed or refused waypoint; the
        // furthest-reaching one is solved through to the end when none is accepted, so what
        // fails further on (IK or safety) is still reported by its waypoint.
        let mut best: Option<(usize, Joints)> = None;
        for q0 in firsts {
            let path = self.solve_path_until(targets, &q0, Some(&|q: &Joints| !accept(q)));
            let reached = path.solutions.iter().position(|s| s.as_ref().map_or(true, |q| !accept(q))).unwrap_or(path.solutions.len());
            if reached == targets.len() {
                return Ok((q0, path));
            }
            if best.as_ref().is_none_or(|b| reached > b.0) {
                best = Some((reached, q0));
            }
        }
        let (_, q0) = best.expect("at least one candidate was tried");
        Ok((q0, self.solve_path(targets, &q0)))
    }

    /// A configuration drawn uniformly within the joint limits.
    pub fn random_configuration(&self, rng: &mut impl Rng) -> Joints {
        let mut q = [0.0; DOF];
        for (v, l) in q.iter_mut().zip(self.robot.limits()) {
            *v = rng.random_range(l.lower..l.upper);
        }
        q
    }

    /// IK for every pose of a trajectory, starting from the robot's current configuration
    /// `start`; each waypoint must stay within `max_joint_jump` of the previous solution.
    pub fn solve_path(&self, targets: &[Pose], start: &Joints) -> JointPath {
        self.solve_path_until(targets, start, None)
    }

    /// [`Planner::solve_path`]; with `stop`, ending after the first waypoint that fails or whose
    /// solution `stop` refuses (the path then has fewer solutions than targets).
    fn solve_path_until(&self, targets: &[Pose], start: &Joints, stop: Option<&dyn Fn(&Joints) -> bool>) -> JointPath {
        let p = &self.params;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut prev = *start;
        let mut solutions = Vec::with_capacity(targets.len());
        for target in targets {
            let warm = self.descend(target, &prev, &prev);
            let mut best: Option<(Joints, f64, usize)> = None;
            let mut closest_err = (warm.position_error, warm.rotation_error);
            let mut consider = |a: &Attempt, best: &mut Option<(Joints, f64, usize)>| {
                if a.position_error + a.rotation_error < closest_err.0 + closest_err.1 {
                    closest_err = (a.position_error, a.rotation_error);
                }
                if a.accepted(p) {
                    let (joint, jump) = max_jump(&a.q, &prev);
                    if best.as_ref().is_none_or(|b| jump < b.1) {
                        *best = Some((a.q, jump, joint));
                    }
                }
            };
            consider(&warm, &mut best);
            let mut tries = 0;
            while best.as_ref().is_none_or(|b| b.1 > p.max_joint_jump) && tries < p.restarts {
                // Near the previous solution first (same branch), then anywhere.
                let start = if tries < p.restarts / 2 {
                    let mut s = prev;
                    for v in s.iter_mut() {
                        *v += rng.random_range(-0.3..0.3);
                    }
                    self.robot.clamp(&s)
                } else {
                    self.random_configuration(&mut rng)
                };
                let a = self.descend(target, &start, &prev);
                consider(&a, &mut best);
                tries += 1;
            }
            let outcome = match best {
                Some((q, jump, _)) if jump <= p.max_joint_jump => Ok(q),
                Some((_, jump, joint)) => Err(IkFailure::Discontinuous { joint: crate::sawyer::ARM_JOINTS[joint], jump, limit: p.max_joint_jump }),
                None => Err(IkFailure::NotConverged { attempts: tries + 1, position_error: closest_err.0, rotation_error: closest_err.1 }),
            };
            let end = stop.is_some_and(|stop| outcome.as_ref().map_or(true, stop));
            if let Ok(q) = &outcome {
                prev = *q;
            }
            solutions.push(outcome);
            if end {
                break;
            }
        }
        JointPath { targets: targets.to_vec(), solutions }
    }
}

/// Joint speed and acceleration limits for timing.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingLimits {
    /// rad/s per joint.
    pub velocity: Joints,
    /// rad/s² per joint.
    pub acceleration: Joints,
}

impl TimingLimits {
    /// The URDF speed limits scaled by `velocity_scale` (0, 1], and one acceleration limit for
    /// every joint (the URDF gives none).
    pub fn from_robot(robot: &Sawyer, velocity_scale: f64, acceleration: f64) -> Self {
        let mut velocity = [0.0; DOF];
        for (v, l) in velocity.iter_mut().zip(robot.limits()) {
            *v = l.velocity * velocity_scale;
        }
        Self { velocity, acceleration: [acceleration; DOF] }
    }
}

/// Why a joint path cannot be timed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    #[error("timing limit of joint {joint} must be positive and finite (velocity {velocity}, acceleration {acceleration})")]
    BadLimit { joint: usize, velocity: f64, acceleration: f64 },
    #[error("waypoint {waypoint}: non-finite joint value")]
    NonFinite { waypoint: usize },
    #[error("joint path is empty")]
    Empty,
}

/// A timed joint trajectory: a C¹ cubic Hermite spline through `positions` at `times` with
/// `velocities` at the knots.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedTrajectory {
    pub times: Vec<f64>,
    pub positions: Vec<Joints>,
    pub velocities: Vec<Joints>,
}

/// Peak |velocity| and |acceleration| of one joint's cubic Hermite segment.
fn segment_peaks(p0: f64, p1: f64, v0: f64, v1: f64, d: f64) -> (f64, f64) {
    if d <= 0.0 {
        return (v0.abs().max(v1.abs()), 0.0);
    }
    let delta = p1 - p0;
    // Acceleration is linear in time: extremes at the ends.
    let a0 = (6.0 * delta - 4.0 * v0 * d - 2.0 * v1 * d) / (d * d);
    let a1 = (-6.0 * delta + 2.0 * v0 * d + 4.0 * v1 * d) / (d * d);
    // Velocity is quadratic: ends, or the vertex where acceleration crosses zero.
    let mut vmax = v0.abs().max(v1.abs());
    if a0 * a1 < 0.0 {
        let s = a0 / (a0 - a1);
        let v = v0 + a0 * d * s + 0.5 * (a1 - a0) * d * s * s;
        vmax = vmax.max(v.abs());
    }
    (vmax, a0.abs().max(a1.abs()))
}

fn knot_velocities(positions: &[Joints], durations: &[f64]) -> Vec<Joints> {
    let n = positions.len();
    let mut vel = vec![[0.0; DOF]; n];
    for k in 1..n.saturating_sub(1) {
        for j in 0..DOF {
            let s1 = if durations[k - 1] > 0.0 { (positions[k][j] - positions[k - 1][j]) / durations[k - 1] } else { 0.0 };
            let s2 = if durations[k] > 0.0 { (positions[k + 1][j] - positions[k][j]) / durations[k] } else { 0.0 };
            // Keep the joint still at reversals so the spline does not overshoot the waypoint.
            vel[k][j] = if s1 * s2 > 0.0 { 0.5 * (s1 + s2) } else { 0.0 };
        }
    }
    vel
}

/// Time a joint path within `limits` (starts and ends at rest).
pub fn time_parameterise(path: &[Joints], limits: &TimingLimits) -> Result<TimedTrajectory, TimingError> {
    if path.is_empty() {
        return Err(TimingError::Empty);
    }
    for j in 0..DOF {
        let (v, a) = (limits.velocity[j], limits.acceleration[j]);
        if !(v.is_finite() && v > 0.0 && a.is_finite() && a > 0.0) {
            return Err(TimingError::BadLimit { joint: j, velocity: v, acceleration: a });
        }
    }
    if let Some(w) = path.iter().position(|q| q.iter().any(|v| !v.is_finite())) {
        return Err(TimingError::NonFinite { waypoint: w });
    }
    let n = path.len();
    let mut durations: Vec<f64> = (1..n)
        .map(|k| {
            (0..DOF)
                .map(|j| {
                    let dq = (path[k][j] - path[k - 1][j]).abs();
                    // Speed bound and the rest-to-rest acceleration bound of one segment.
                    (dq / limits.velocity[j]).max((dq / limits.acceleration[j]).sqrt())
                })
                .fold(0.0, f64::max)
        })
        .collect();
    // Stretch violating segments; each pass scales a segment by the factor its worst joint
    // needs (speed ∝ 1/d, acceleration ∝ 1/d²), with a little slack so the loop settles.
    for _ in 0..200 {
        let vel = knot_velocities(path, &durations);
        let mut changed = false;
        for k in 0..n - 1 {
            let mut factor: f64 = 1.0;
            for j in 0..DOF {
                let (vm, am) = segment_peaks(path[k][j], path[k + 1][j], vel[k][j], vel[k + 1][j], durations[k]);
                factor = factor.max(vm / limits.velocity[j]).max((am / limits.acceleration[j]).sqrt());
            }
            if factor > 1.0 + 1e-9 {
                durations[k] *= factor * 1.01;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // Whatever remains after the local passes: one global stretch, exact for splines because
    // scaling all durations by f scales every velocity by 1/f and acceleration by 1/f².
    let vel = knot_velocities(path, &durations);
    let mut global: f64 = 1.0;
    for k in 0..n - 1 {
        for j in 0..DOF {
            let (vm, am) = segment_peaks(path[k][j], path[k + 1][j], vel[k][j], vel[k + 1][j], durations[k]);
            global = global.max(vm / limits.velocity[j]).max((am / limits.acceleration[j]).sqrt());
        }
    }
    if global > 1.0 {
        for d in durations.iter_mut() {
            *d *= global * (1.0 + 1e-9);
        }
    }
    let velocities = knot_velocities(path, &durations);
    let mut times = Vec::with_capacity(n);
    let mut t = 0.0;
    times.push(t);
    for d in &durations {
        t += d;
        times.push(t);
    }
    Ok(TimedTrajectory { times, positions: path.to_vec(), velocities })
}

impl TimedTrajectory {
    /// Total duration, seconds.
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Position and velocity at time `t` (clamped to the trajectory).
    pub fn sample(&self, t: f64) -> (Joints, Joints) {
        let n = self.times.len();
        if n == 0 {
            return ([0.0; DOF], [0.0; DOF]);
        }
        if n == 1 || t <= 0.0 || !t.is_finite() {
            return (self.positions[0], self.velocities[0]);
        }
        if t >= self.duration() {
            return (self.positions[n - 1], self.velocities[n - 1]);
        }
        let k = self.times.partition_point(|&x| x <= t).saturating_sub(1).min(n - 2);
        let d = self.times[k + 1] - self.times[k];
        if d <= 0.0 {
            return (self.positions[k + 1], self.velocities[k + 1]);
        }
        let s = (t - self.times[k]) / d;
        let (h00, h10, h01, h11) = (2.0 * s.powi(3) - 3.0 * s * s + 1.0, s.powi(3) - 2.0 * s * s + s, -2.0 * s.powi(3) + 3.0 * s * s, s.powi(3) - s * s);
        let (g00, g10, g01, g11) = (6.0 * s * s - 6.0 * s, 3.0 * s * s - 4.0 * s + 1.0, -6.0 * s * s + 6.0 * s, 3.0 * s * s - 2.0 * s);
        let mut q = [0.0; DOF];
        let mut v = [0.0; DOF];
        for j in 0..DOF {
            let (p0, p1, v0, v1) = (self.positions[k][j], self.positions[k + 1][j], self.velocities[k][j], self.velocities[k + 1][j]);
            q[j] = h00 * p0 + h10 * d * v0 + h01 * p1 + h11 * d * v1;
            v[j] = (g00 * p0 + g10 * d * v0 + g01 * p1 + g11 * d * v1) / d;
        }
        (q, v)
    }

    /// Peak |velocity| and |acceleration| of each joint over the whole trajectory (exact for the spline).
    pub fn peaks(&self) -> (Joints, Joints) {
        let mut vmax = [0.0; DOF];
        let mut amax = [0.0; DOF];
        for k in 0..self.times.len().saturating_sub(1) {
            let d = self.times[k + 1] - self.times[k];
            for j in 0..DOF {
                let (v, a) = segment_peaks(self.positions[k][j], self.positions[k + 1][j], self.velocities[k][j], self.velocities[k + 1][j], d);
                vmax[j] = f64::max(vmax[j], v);
                amax[j] = f64::max(amax[j], a);
            }
        }
        (vmax, amax)
    }
}

/// Translation distance and rotation angle between the grip site at `q` and `target`.
pub fn pose_error(robot: &Sawyer, q: &Joints, target: &Pose) -> (f64, f64) {
    rpx_core::geometry::pose_distance(&robot.forward(q), target)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::geometry::interpolate_pose;

    fn arm() -> Sawyer {
        Sawyer::load_default().unwrap()
    }

    /// Random reachable poses (FK of random configurations kept a little inside the limits),
    /// solved from a fixed, unrelated seed: the solver must find them to < 1 mm / 0.01 rad.
    #[test]
    fn ik_reaches_poses_across_the_workspace() {
        let arm = arm();
        let planner = Planner::new(&arm, IkParams::default());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let home = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..40 {
            let mut q = planner.random_configuration(&mut rng);
            for (v, l) in q.iter_mut().zip(arm.limits()) {
                *v = v.clamp(l.lower + 0.05, l.upper - 0.05);
            }
            let target = arm.forward(&q);
            let sol = planner.solve(&target, &home).unwrap_or_else(|e| panic!("pose {i}: {e}"));
            let (dt, dr) = pose_error(&arm, &sol, &target);
            assert!(dt < 1e-3 && dr < 0.01, "pose {i}: {dt} m {dr} rad");
            assert!(arm.within_limits(&sol, 0.0));
            worst = (worst.0.max(dt), worst.1.max(dr));
        }
        assert!(worst.0 < 1e-3);
    }

    #[test]
    fn path_is_continuous() {
        let arm = arm();
        let planner = Planner::new(&arm, IkParams::default());
        let q0 = [0.2, -0.6, 0.1, 1.4, -0.2, 0.9, 0.3];
        let q1 = [-0.3, -0.2, 0.3, 1.0, 0.2, 1.2, -0.4];
        let (a, b) = (arm.forward(&q0), arm.forward(&q1));
        let targets: Vec<_> = (0..=30).map(|k| interpolate_pose(&a, &b, k as f64 / 30.0)).collect();
        let path = planner.solve_path(&targets, &q0);
        let mut prev = q0;
        for (i, s) in path.solutions.iter().enumerate() {
            let q = s.as_ref().unwrap_or_else(|e| panic!("waypoint {i}: {e}"));
            let (dt, dr) = pose_error(&arm, q, &targets[i]);
            assert!(dt < 1e-3 && dr < 0.01);
            assert!(max_jump(q, &prev).1 <= planner.params().max_joint_jump);
            prev = *q;
        }
    }

    /// Descent's aim and acceptance are apart: an aim no descent reaches (0 m) still accepts a
    /// solution within the accept tolerances, and accept tolerances of 0 refuse it.
    #[test]
    fn a_solution_short_of_the_aim_is_accepted_within_the_accept_tolerance() {
        let arm = arm();
        let q = [0.2, -0.6, 0.1, 1.4, -0.2, 0.9, 0.3];
        let target = arm.forward(&q);
        let home = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
        let unreachable_aim = IkParams { position_tolerance: 0.0, rotation_tolerance: 0.0, restarts: 2, ..Default::default() };
        let sol = Planner::new(&arm, unreachable_aim.clone()).solve(&target, &home).unwrap();
        let (dt, dr) = pose_error(&arm, &sol, &target);
        assert!(dt < 1e-3 && dr < 0.01, "{dt} m {dr} rad");
        let strict = IkParams { accept_position_tolerance: 0.0, accept_rotation_tolerance: 0.0, ..unreachable_aim };
        let e = Planner::new(&arm, strict).solve(&target, &home).unwrap_err();
        assert!(matches!(e, IkFailure::NotConverged { attempts: 3, .. }), "{e}");
    }

    #[test]
    fn unreachable_pose_fails_clearly() {
        let arm = arm();
        let params = IkParams { restarts: 3, ..Default::default() };
        let planner = Planner::new(&arm, params);
        let far = Pose::translation(3.0, 0.0, 0.5);
        let path = planner.solve_path(&[far], &[0.0; DOF]);
        let e = path.solutions[0].clone().unwrap_err();
        assert!(matches!(e, IkFailure::NotConverged { attempts: 4, .. }), "{e}");
        assert!(e.to_string().contains("did not converge"));
    }

    #[test]
    fn timing_respects_limits() {
        let arm = arm();
        let limits = TimingLimits::from_robot(&arm, 0.5, 1.5);
        let path: Vec<Joints> = (0..20)
            .map(|k| {
                let t = k as f64 / 19.0;
                [t, -0.5 + 0.3 * (6.0 * t).sin(), 0.2 * t, 1.0 + t, -t, 0.5 * (3.0 * t).cos(), 2.0 * t]
            })
            .collect();
        let traj = time_parameterise(&path, &limits).unwrap();
        let (vmax, amax) = traj.peaks();
        for j in 0..DOF {
            assert!(vmax[j] <= limits.velocity[j] * (1.0 + 1e-6), "joint {j} speed {}", vmax[j]);
            assert!(amax[j] <= limits.acceleration[j] * (1.0 + 1e-6), "joint {j} accel {}", amax[j]);
        }
        // Passes through the waypoints, starts and ends at rest.
        for (t, q) in traj.times.iter().zip(&path) {
            let (s, _) = traj.sample(*t);
            assert!(s.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-9));
        }
        assert_eq!(traj.velocities[0], [0.0; DOF]);
        assert_eq!(*traj.velocities.last().unwrap(), [0.0; DOF]);
        // Finite differences of sampled positions agree with the reported peaks.
        let dt = 1e-3;
        let mut t = 0.0;
        while t + dt < traj.duration() {
            let (a, _) = traj.sample(t);
            let (b, _) = traj.sample(t + dt);
            for j in 0..DOF {
                assert!(((b[j] - a[j]) / dt).abs() <= limits.velocity[j] * 1.01);
            }
            t += dt;
        }
        // Not absurdly slow: joint 6 moves 2 rad at ≤ 2.27 rad/s.
        assert!(traj.duration() < 10.0, "{}", traj.duration());
        assert!(time_parameterise(&[], &limits).is_err());
    }
}
#[cfg(test)]
mod clearance_tests {
    use super::*;

    /// A level approach 6 cm over the table, the jaws closing up and down: plain IK leaves the
    /// wrist's links on the table
    /// (measured: 2.2–2.6 cm under it), IK with a clearance lifts them in the null space until
    /// only what the pose itself holds low remains (the flange's cylinder beside the grip site,
    /// 5 mm over the table), and both reach the pose.
    #[test]
    fn clearance_lifts_the_wrist_off_the_table_where_the_null_space_allows() {
        let arm = Sawyer::load_default().unwrap();
        let table = Plane::horizontal(-0.1);
        let level = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), std::f64::consts::FRAC_PI_2)
            * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let q0 = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
        let lowest = |q: &Joints| crate::safety::link_heights(&arm, q, &table).into_iter().fold(f64::INFINITY, f64::min);
        for (x, y) in [(0.6, -0.2), (0.5, 0.0)] {
            let target = Pose::from_parts(nalgebra::Translation3::new(x, y, -0.04), level);
            let plain = Planner::new(&arm, IkParams::default()).solve(&target, &q0).unwrap();
            let lifted = Planner::new(&arm, IkParams::default()).with_clearance(table, 0.02).solve(&target, &q0).unwrap();
            for q in [&plain, &lifted] {
                let (pe, re) = pose_error(&arm, q, &target);
                assert!(pe < 1e-3 && re < 1e-2, "({x}, {y}): {pe} m, {re} rad");
            }
            assert!(lowest(&plain) < 0.0, "({x}, {y}): plain IK's lowest link {:.4} m", lowest(&plain));
            assert!(lowest(&lifted) > 0.004, "({x}, {y}): lifted lowest link {:.4} m", lowest(&lifted));
        }
    }
}
