//! Kinematics of the lifting-turnover mechanism: joint positions ↔ each
//! side's platform pose (centre along the rail, depth below the rail,
//! turnover angle), with derivatives up to jerk for trajectories, and the
//! task-space Jacobian through which the fluid resistance acts.
//!
//! Each side is a two-slider parallel lift. Slider a sits at `x_a = l_a − s0`,
//! slider b at `x_b = l_b + s0` on a horizontal rail (x along the rail, z up,
//! rail at z = 0); two links of length `L1` meet at the platform apex below
//! the rail. With the half-spread `s = s0 + (l_b − l_a)/2` the apex is at
//! `x_c = (l_a + l_b)/2`, `z = −d`, depth `d = √(L1² − s²)`.

use nalgebra::SMatrix;

use crate::config::HcmConfig;
use crate::dynamics::Vector;

/// Index of each side's joints in the 6-vector q = (l1, l2, l3, l4, φ1, φ2).
pub const SIDE_JOINTS: [(usize, usize, usize); 2] = [(0, 1, 4), (2, 3, 5)];

/// The geometry both sides share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftGeometry {
    /// Link length `L1` (m).
    pub link_length: f64,
    /// Half-spread of the sliders in the home pose, `s0 = L1·sin(θ/2)` (m).
    pub home_half_spread: f64,
}

/// One side's platform pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SidePose {
    /// Apex position along the rail (m).
    pub centre: f64,
    /// Apex depth below the slider rail (m, positive down).
    pub depth: f64,
    /// Turnover angle of the body-fixing frame, equal to the wheel angle φ (rad).
    pub turnover: f64,
}

/// A scalar and its first three time derivatives.
pub type Jet = [f64; 4];

/// Smallest `L1² − s²` the kinematics accepts before clamping (m²); keeps
/// the model finite if a hard stop is overrun (see docs/model.md).
const MIN_DEPTH_SQUARED: f64 = 1e-8;

/// Kinematic quantities of one side at a state, used by the dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideState {
    /// Half-spread `s` (m).
    pub s: f64,
    /// Depth `d = √(L1² − s²)` (m).
    pub depth: f64,
    /// `∂d/∂s = −s/d`.
    pub dd_ds: f64,
    /// `∂²d/∂s² = −L1²/d³`.
    pub d2d_ds2: f64,
    /// `ṡ` (m/s).
    pub s_dot: f64,
    /// Apex position along the rail (m).
    pub centre: f64,
}

impl LiftGeometry {
    /// The geometry of a parameter set.
    pub fn from_config(config: &HcmConfig) -> Self {
        Self {
            link_length: config.mechanism.L1,
            home_half_spread: config.home_half_spread(),
        }
    }

    /// Depth for a half-spread, clamped near the singular pose `s = ±L1`.
    pub fn depth_of_half_spread(&self, s: f64) -> f64 {
        (self.link_length * self.link_length - s * s)
            .max(MIN_DEPTH_SQUARED)
            .sqrt()
    }

    /// One side's kinematic state from its slider positions and speeds.
    pub fn side_state(&self, la: f64, lb: f64, la_dot: f64, lb_dot: f64) -> SideState {
        let s = self.home_half_spread + (lb - la) / 2.0;
        let depth = self.depth_of_half_spread(s);
        let l2 = self.link_length * self.link_length;
        SideState {
            s,
            depth,
            dd_ds: -s / depth,
            d2d_ds2: -l2 / (depth * depth * depth),
            s_dot: (lb_dot - la_dot) / 2.0,
            centre: (la + lb) / 2.0,
        }
    }

    /// Forward kinematics: both sides' platform poses from q.
    pub fn forward(&self, q: &Vector<6>) -> [SidePose; 2] {
        SIDE_JOINTS.map(|(ia, ib, iw)| {
            let st = self.side_state(q[ia], q[ib], 0.0, 0.0);
            SidePose {
                centre: st.centre,
                depth: st.depth,
                turnover: q[iw],
            }
        })
    }

    /// Inverse kinematics: q from both sides' platform poses. `None` if a
    /// depth is outside the reachable range (0, L1).
    pub fn inverse(&self, poses: &[SidePose; 2]) -> Option<Vector<6>> {
        let mut q = Vector::<6>::zeros();
        for (pose, (ia, ib, iw)) in poses.iter().zip(SIDE_JOINTS) {
            let (la, lb) = self.sliders_of(pose.centre, pose.depth)?;
            q[ia] = la;
            q[ib] = lb;
            q[iw] = pose.turnover;
        }
        Some(q)
    }

    /// Slider positions `(l_a, l_b)` placing the apex at `centre`, `depth`.
    pub fn sliders_of(&self, centre: f64, depth: f64) -> Option<(f64, f64)> {
        if !(depth > 0.0 && depth < self.link_length) {
            return None;
        }
        let s = (self.link_length * self.link_length - depth * depth).sqrt();
        Some((
            centre - s + self.home_half_spread,
            centre + s - self.home_half_spread,
        ))
    }

    /// Inverse kinematics of one side with derivatives: the sliders' position,
    /// velocity, acceleration and jerk from the apex centre's and depth's.
    /// `None` if the depth is outside (0, L1).
    pub fn sliders_of_jet(&self, centre: &Jet, depth: &Jet) -> Option<(Jet, Jet)> {
        let l2 = self.link_length * self.link_length;
        let d = depth[0];
        if !(d > 0.0 && d < self.link_length) {
            return None;
        }
        let s = (l2 - d * d).sqrt();
        // Derivatives of s(d) = √(L1² − d²) with respect to d.
        let s1 = -d / s;
        let s2 = -l2 / (s * s * s);
        let s3 = -3.0 * l2 * d / (s * s * s * s * s);
        let (d1, d2, d3) = (depth[1], depth[2], depth[3]);
        // Faà di Bruno up to third order.
        let s_jet = [
            s,
            s1 * d1,
            s2 * d1 * d1 + s1 * d2,
            s3 * d1 * d1 * d1 + 3.0 * s2 * d1 * d2 + s1 * d3,
        ];
        let mut la = [0.0; 4];
        let mut lb = [0.0; 4];
        for k in 0..4 {
            la[k] = centre[k] - s_jet[k];
            lb[k] = centre[k] + s_jet[k];
        }
        la[0] += self.home_half_spread;
        lb[0] -= self.home_half_spread;
        Some((la, lb))
    }

    /// The task-space Jacobian of the fluid resistance: rows are the upward
    /// velocities of the left and right platform apex, `ż_k = J q̇` (2 × 6).
    pub fn fluid_jacobian(&self, q: &Vector<6>) -> SMatrix<f64, 2, 6> {
        let mut j = SMatrix::<f64, 2, 6>::zeros();
        for (row, (ia, ib, _)) in SIDE_JOINTS.into_iter().enumerate() {
            let st = self.side_state(q[ia], q[ib], 0.0, 0.0);
            // z = −d(s), s = s0 + (l_b − l_a)/2.
            j[(row, ia)] = st.dd_ds / 2.0;
            j[(row, ib)] = -st.dd_ds / 2.0;
        }
        j
    }

    /// Joint forces produced by upward forces `f` (N) on the two platforms:
    /// `Jᵀ f`, equal to the paper's `(J_invᵀ)⁺ f` (docs/model.md).
    pub fn fluid_joint_force(&self, q: &Vector<6>, f: &[f64; 2]) -> Vector<6> {
        self.fluid_jacobian(q).transpose() * nalgebra::Vector2::new(f[0], f[1])
    }
}
