//! What a run is set to: the runner's settings, and the defaults that follow a plan's scene
//! (gains from time constants for its depth, focal length and speeds, the initial estimates
//! from what it knows) — vsrun's defaults, here so that a Rust user of the core gets them too.

use nalgebra::{Rotation3, Vector3};

use crate::core::control::{AccelLimits, AdaptationGate, Configuration, Estimates, Gains, GainsError, TimeConstants};
use crate::core::geometry::homography::NormalFit;
use crate::core::hold::Hold;
use crate::core::robot::{CommandFrame, Mounting};
use crate::io::plan::Plan;

#[derive(Clone, Debug)]
pub struct RunSettings {
    pub configuration: Configuration,
    pub gains: Gains,
    /// Gaussian noise added to each measured corner coordinate, σ in pixels.
    pub noise_sigma_px: f64,
    /// Third-order Butterworth on the image data, cutoff in rad/s.
    pub filter_cutoff_rad_s: Option<f64>,
    /// What the filter acts on.
    pub filter_on: FilterOn,
    /// R* used in (5) instead of the plan's (e.g. the coarse diag{1, −1, −1}).
    pub r_star_override: Option<Rotation3<f64>>,
    pub v_max: f64,
    pub omega_max: f64,
    /// Limits on how fast the commanded ‖v‖ (m/s²) and ‖ω‖ (rad/s²) change from one frame
    /// to the next (infinite: none). A lost tag still commands zero at once.
    pub a_max: f64,
    pub alpha_max: f64,
    /// The command ramps from zero to the law's over this long after the start (and after a
    /// restart), seconds (0: none).
    pub soft_start_secs: f64,
    pub seed: u64,
    pub initial_estimates: Estimates,
    /// Where `initial_estimates` came from (in the summary and the first record).
    pub initial_from: String,
    /// Where in the hold interval the feed-forward rates are evaluated, in frame periods
    /// (0: at the frame time, as a continuous-time law; 0.5: mid-hold).
    pub feedforward_lead: f64,
    /// How the robot keeps the command until the next frame, which the command is corrected
    /// for ([`crate::core::hold`]); `Auto` follows the command frame.
    pub hold: Hold,
    /// The adaptation scaled down while the error is large ([`AdaptationGate`]); `None`: the
    /// paper's rates.
    pub adaptation_gate: Option<AdaptationGate>,
    /// Frames for which the last command is held when the tag is lost (then zero).
    pub hold_frames: u32,
    /// The frame the command is also given in (`command_in` of the records), and the
    /// transforms that takes.
    pub command_frame: CommandFrame,
    pub mounting: Mounting,
    /// How R̄ is taken from H with n* known; `None`: in pixels for the plan's n*, in the
    /// Frobenius norm for a normal from `r_star_override` (a guess).
    pub normal_fit: Option<NormalFit>,
}

/// Where the Butterworth filter acts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum FilterOn {
    /// On p_i − p_di(t), the corners' departure from the plan's desired corners, which are
    /// added back after the filter: the planned motion is known, so only the unplanned part
    /// (slow when tracking works) is filtered and the filter's lag does not trail the plan.
    #[default]
    Residual,
    /// On the corner coordinates themselves, as the paper's Section VIII says (its lag
    /// trails the planned motion by ~0.2 s at 10 rad/s).
    Image,
    /// An observer whose model is the command: the corners predicted from the last
    /// estimate's pose (R = R̄ R* (5), O_1 from p_1, α_1 and z_1* (10)) moved by the command
    /// held over one frame period, corrected towards the measured ones by a first-order
    /// gain 1 − exp(−ω_c T). Neither the planned nor the commanded motion is delayed (the
    /// start's transient included); needs the plan's x_f* (else as `Residual`).
    Command,
}

impl Default for RunSettings {
    /// The paper's settings: the fixed camera with the noise-free gains (59) and ẑ_1*(0) = 0,
    /// no noise, no filter, no velocity limit, the feed-forward at the hold's midpoint and the
    /// command corrected for the hold, zero at once when lost, commands in the paper's frame.
    /// vsrun's defaults, which follow the plan's scene, are [`RunSettings::for_plan`].
    fn default() -> Self {
        Self {
            configuration: Configuration::FixedCamera,
            gains: Gains::paper_noise_free(),
            noise_sigma_px: 0.0,
            filter_cutoff_rad_s: None,
            filter_on: FilterOn::Residual,
            r_star_override: None,
            v_max: f64::INFINITY,
            omega_max: f64::INFINITY,
            a_max: f64::INFINITY,
            alpha_max: f64::INFINITY,
            soft_start_secs: 0.0,
            seed: 1,
            initial_estimates: Estimates::default(),
            initial_from: "the paper's ẑ_1*(0) = 0".into(),
            feedforward_lead: 0.5,
            hold: Hold::Auto,
            adaptation_gate: None,
            hold_frames: 0,
            command_frame: CommandFrame::Paper,
            mounting: Mounting::default(),
            normal_fit: None,
        }
    }
}

/// Where a run's gains come from.
#[derive(Clone, Debug)]
pub enum GainsFrom {
    /// From time constants for the plan's scene (vsrun's default; the paper's preset when the
    /// plan does not know its reference depth).
    Auto(TimeConstants),
    /// Given (a preset or a file), with what to call them.
    Given { gains: Gains, from: String },
}

/// The gains for `plan` and a line saying which they are and why (for the run's opening
/// message); for given gains, the time constants they make on this scene too.
pub fn choose_gains(
    plan: &Plan,
    configuration: Configuration,
    from: &GainsFrom,
) -> Result<(Gains, String), GainsError> {
    let scale = plan.task_scale();
    let (g, said) = match (from, &scale) {
        (GainsFrom::Auto(tc), Some(s)) => {
            tc.validate()?;
            (
                tc.gains(s, configuration),
                format!(
                    "from time constants τ_v {} s, τ_ω {} s, adaptation {} s for this scene (z_1* {:.3} m, f {:.0} px, |ṗ_ed| {:.1} px/s, |Θ̇_d| {:.3} rad/s)",
                    tc.tau_v, tc.tau_omega, tc.tau_z, s.z1_star_m, s.focal_px, s.p_dot_rms, s.theta_dot_rms
                ),
            )
        }
        (GainsFrom::Auto(tc), None) => {
            tc.validate()?;
            let g = match configuration {
                Configuration::FixedCamera => Gains::paper_noise_free(),
                Configuration::CameraInHand => Gains::camera_in_hand(),
            };
            (g, "the paper's preset: the plan does not know its reference depth (no x_f*), so no gains can be derived for its scene".to_string())
        }
        (GainsFrom::Given { gains, from }, _) => (*gains, from.clone()),
    };
    g.validate()?;
    let round = |v: &Vector3<f64>| v.iter().map(|k| (k * 1000.0).round() / 1000.0).collect::<Vec<_>>();
    let mut line = format!(
        "gains {said}: K_v {:?}, K_ω {:?}, γ_1 {:.3e}, Γ_2 [{:.3e}, {:.3e}, {:.3e}]",
        round(&g.k_v),
        round(&g.k_omega),
        g.gamma1,
        g.gamma2.x,
        g.gamma2.y,
        g.gamma2.z
    );
    if let (Some(s), GainsFrom::Given { .. }) = (&scale, from) {
        let t = g.time_constants(s, configuration);
        line += &format!(
            " (on this scene: τ_v {:.2} s, τ_ω {:.2} s, τ_z {:.3e} s, τ_s {:.3e} s)",
            t.tau_v, t.tau_omega, t.tau_z, t.tau_s
        );
    }
    Ok((g, line))
}

/// The adaptation gate that goes with `from`: for gains from time constants, for the plan's
/// focal length ([`AdaptationGate::for_focal`]) when the plan knows its scene; none for given
/// gains (the paper's rates).
pub fn auto_gate(plan: &Plan, from: &GainsFrom) -> Option<AdaptationGate> {
    match from {
        GainsFrom::Auto(_) => plan.task_scale().map(|s| AdaptationGate::for_focal(s.focal_px)),
        GainsFrom::Given { .. } => None,
    }
}

/// The acceleration limits that go with `from`: for gains from time constants, those of
/// [`TimeConstants::limits`] for the plan's scene; none for given gains (the paper's law as
/// written) or a plan that does not know its scene.
pub fn auto_limits(plan: &Plan, from: &GainsFrom) -> Option<AccelLimits> {
    match from {
        GainsFrom::Auto(tc) => plan.task_scale().map(|s| tc.limits(&s)),
        GainsFrom::Given { .. } => None,
    }
}

/// ẑ_1*(0) and ŝ_1(0): those given (each with who gave it, for the line), else what the plan
/// knows (its reference depth; the tag's first corner s_1 for the fixed camera), else the
/// paper's zeros; and a line saying which.
pub fn initial_estimates(
    plan: &Plan,
    configuration: Configuration,
    z1_star: Option<(f64, &str)>,
    s1: Option<(Vector3<f64>, &str)>,
) -> (Estimates, String) {
    let (z1_star, z_from) = match z1_star {
        Some((z, by)) => (z, by.to_string()),
        None => match plan.reference_depth() {
            Some(z) => (z, format!("the plan's reference depth z_1* = {z:.4} m")),
            None => (0.0, "0: the plan does not know its reference depth (no x_f*)".to_string()),
        },
    };
    let (s1, s_from) = match (s1, configuration) {
        (Some((v, by)), _) => (v, by.to_string()),
        (None, Configuration::FixedCamera) => {
            (plan.target().points[0], "ŝ_1(0) the plan's s_1 (the tag's first corner in F)".to_string())
        }
        (None, Configuration::CameraInHand) => (Vector3::zeros(), "ŝ_1 unused in hand".to_string()),
    };
    (Estimates { z1_star, s1 }, format!("ẑ_1*(0) = {z1_star:.4} m: {z_from}; {s_from}"))
}

impl RunSettings {
    /// vsrun's defaults for `plan`: gains from the default time constants for its scene
    /// ([`choose_gains`]) with the adaptation gate and the acceleration limits that go with
    /// them ([`auto_gate`], [`auto_limits`]), the initial estimates from what it knows
    /// ([`initial_estimates`]), the rest as [`RunSettings::default`].
    pub fn for_plan(plan: &Plan, configuration: Configuration) -> Self {
        let from = GainsFrom::Auto(TimeConstants::default());
        let gains =
            choose_gains(plan, configuration, &from).map(|(g, _)| g).unwrap_or_else(|_| Gains::paper_noise_free());
        let (initial_estimates, initial_from) = initial_estimates(plan, configuration, None, None);
        let adaptation_gate = auto_gate(plan, &from);
        let limits = auto_limits(plan, &from).unwrap_or(AccelLimits { a_max: f64::INFINITY, alpha_max: f64::INFINITY });
        Self {
            configuration,
            gains,
            initial_estimates,
            initial_from,
            adaptation_gate,
            a_max: limits.a_max,
            alpha_max: limits.alpha_max,
            ..Self::default()
        }
    }
}
