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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::control::GainsError;
    use crate::sim::Scenario;

    /// The paper's scenario as a plan (its camera: f 1267.5 px, 512², principal point (257, 253)).
    fn plan() -> Plan {
        static PLAN: std::sync::OnceLock<Plan> = std::sync::OnceLock::new();
        PLAN.get_or_init(|| crate::io::plan::projected(&Scenario::paper(), 30.0, 20.0).unwrap()).clone()
    }

    #[test]
    fn the_default_settings_are_the_papers_law_as_written() {
        let s = RunSettings::default();
        assert_eq!((s.configuration, s.gains), (Configuration::FixedCamera, Gains::paper_noise_free()));
        assert_eq!(s.initial_estimates, Estimates { z1_star: 0.0, s1: Vector3::zeros() });
        assert!(
            s.v_max.is_infinite() && s.omega_max.is_infinite() && s.a_max.is_infinite() && s.alpha_max.is_infinite()
        );
        assert!(s.adaptation_gate.is_none() && s.filter_cutoff_rad_s.is_none() && s.r_star_override.is_none());
        assert_eq!((s.noise_sigma_px, s.soft_start_secs, s.feedforward_lead, s.hold_frames), (0.0, 0.0, 0.5, 0));
        assert_eq!(
            (s.hold, s.command_frame, s.filter_on, s.normal_fit),
            (Hold::Auto, CommandFrame::Paper, FilterOn::Residual, None)
        );
    }

    #[test]
    fn for_plan_takes_gains_gate_limits_and_estimates_from_the_scene() {
        let plan = plan();
        let z = plan.reference_depth().unwrap();
        // z_1* = (R* s_1 + x_f*)_z on the paper's scene: about 4 m.
        assert!((z - 4.0).abs() < 0.1, "z_1* {z}");
        let f = 12.5 * 101.4;
        // The farthest image corner of the 512² image from (257, 253), over f.
        let reach = (257.0f64 / f).hypot(259.0 / f);
        for cfg in [Configuration::FixedCamera, Configuration::CameraInHand] {
            let s = RunSettings::for_plan(&plan, cfg);
            // The default time constants τ_v 0.3 s, τ_ω 0.7 s: K_v = z_1*/τ_v, K_ω = 1/τ_ω.
            assert!((s.gains.k_v - Vector3::repeat(z / 0.3)).norm() < 1e-12, "{cfg:?}: {:?}", s.gains.k_v);
            assert!((s.gains.k_omega - Vector3::repeat(1.0 / 0.7)).norm() < 1e-12);
            assert!(s.gains.validate().is_ok());
            // The gate at 2 % of f and 0.05 rad; a_max = z_1* reach/τ_v², α_max = π/τ_ω².
            assert_eq!(s.adaptation_gate, Some(AdaptationGate { e_v_px: 0.02 * f, e_omega_rad: 0.05 }));
            assert!(
                (s.a_max - z * reach / 0.09).abs() < 1e-9 && (s.alpha_max - std::f64::consts::PI / 0.49).abs() < 1e-12
            );
            assert_eq!(s.initial_estimates.z1_star, z);
            assert!(s.initial_from.contains("the plan's reference depth"), "{}", s.initial_from);
            // The rest as the paper's.
            assert_eq!((s.configuration, s.hold_frames, s.v_max), (cfg, 0, f64::INFINITY));
        }
        let fixed = RunSettings::for_plan(&plan, Configuration::FixedCamera);
        assert_eq!(fixed.initial_estimates.s1, Vector3::new(0.1, -0.1, 0.0), "ŝ_1(0) = s_1 (53)");
        let in_hand = RunSettings::for_plan(&plan, Configuration::CameraInHand);
        assert_eq!(in_hand.initial_estimates.s1, Vector3::zeros());
        assert!(in_hand.initial_from.ends_with("ŝ_1 unused in hand"));
        // In hand the ẑ_1* regressor (49) also carries f |Θ̇_d| times O_1's offset: a smaller γ_1.
        assert!(in_hand.gains.gamma1 < fixed.gains.gamma1);
    }

    #[test]
    fn a_plan_that_does_not_know_its_depth_gets_the_papers_presets() {
        let mut plan = plan();
        plan.reference.x_f_star = None;
        assert!(plan.reference_depth().is_none() && plan.task_scale().is_none());
        for (cfg, gains) in [
            (Configuration::FixedCamera, Gains::paper_noise_free()),
            (Configuration::CameraInHand, Gains::camera_in_hand()),
        ] {
            let s = RunSettings::for_plan(&plan, cfg);
            assert_eq!(s.gains, gains);
            assert_eq!(s.initial_estimates.z1_star, 0.0);
            assert!(s.initial_from.starts_with("ẑ_1*(0) = 0.0000 m: 0: the plan does not know its reference depth"));
            assert!(s.adaptation_gate.is_none() && s.a_max.is_infinite() && s.alpha_max.is_infinite());
            let (_, line) = choose_gains(&plan, cfg, &GainsFrom::Auto(TimeConstants::default())).unwrap();
            assert!(line.contains("the paper's preset: the plan does not know its reference depth"), "{line}");
        }
    }

    #[test]
    fn given_gains_are_kept_checked_and_come_without_gate_or_limits() {
        let plan = plan();
        let given = GainsFrom::Given { gains: Gains::paper_noisy(), from: "the preset paper60".into() };
        let (g, line) = choose_gains(&plan, Configuration::FixedCamera, &given).unwrap();
        assert_eq!(g, Gains::paper_noisy());
        assert!(line.starts_with("gains the preset paper60: K_v [17.0, 11.0, 9.0], K_ω [0.4, 0.4, 0.4]"), "{line}");
        // What they make on this scene: τ_v = z_1*/min K_v, τ_ω = 1/min K_ω.
        let tau_v = plan.reference_depth().unwrap() / 9.0;
        assert!(line.contains(&format!("(on this scene: τ_v {tau_v:.2} s, τ_ω 2.50 s")), "{line}");
        assert!(auto_gate(&plan, &given).is_none() && auto_limits(&plan, &given).is_none());
        // Refused, naming the gain: a non-positive given gain, a non-positive time constant.
        let bad = GainsFrom::Given { gains: Gains { gamma1: 0.0, ..Gains::paper_noise_free() }, from: "a file".into() };
        assert_eq!(
            choose_gains(&plan, Configuration::FixedCamera, &bad).unwrap_err(),
            GainsError::NotPositive { name: "gamma1", value: 0.0 }
        );
        let bad = GainsFrom::Auto(TimeConstants { tau_omega: -1.0, ..TimeConstants::default() });
        assert_eq!(
            choose_gains(&plan, Configuration::FixedCamera, &bad).unwrap_err(),
            GainsError::NotPositive { name: "tau_omega", value: -1.0 }
        );
        // Auto gains say the time constants and the scene they were derived for.
        let (_, line) =
            choose_gains(&plan, Configuration::FixedCamera, &GainsFrom::Auto(TimeConstants::default())).unwrap();
        assert!(
            line.starts_with("gains from time constants τ_v 0.3 s, τ_ω 0.7 s, adaptation 2 s for this scene (z_1* 3.977 m, f 1268 px,"),
            "{line}"
        );
    }

    #[test]
    fn the_papers_gains_as_time_constants_on_its_scene() {
        // docs/equations.md: the paper's K_v (59) on its scene (z_1* ≈ 4.0 m) is τ_v = 0.66 /
        // 0.50 / 0.80 s, its γ_1 = 3·10⁻⁶ τ_z ≈ 190 s, its Γ_2 τ_s ≈ 0.8 s.
        let plan = plan();
        let scale = plan.task_scale().unwrap();
        let z = scale.z1_star_m;
        assert!((z - 4.0).abs() < 0.05, "{z}");
        let g = Gains::paper_noise_free();
        for (k, want) in [(g.k_v.x, 0.66), (g.k_v.y, 0.50), (g.k_v.z, 0.80)] {
            assert!((z / k - want).abs() < 0.005, "τ_v = {} s for K_v {k}, documented {want}", z / k);
        }
        let t = g.time_constants(&scale, Configuration::FixedCamera);
        println!("τ_z {} s, τ_s {} s", t.tau_z, t.tau_s);
        assert!((t.tau_z / 190.0 - 1.0).abs() < 0.05, "τ_z {} s, documented ≈ 190", t.tau_z);
        assert!((t.tau_s - 0.8).abs() < 0.05, "τ_s {} s, documented ≈ 0.8", t.tau_s);
    }

    #[test]
    fn initial_estimates_given_override_the_plans_and_say_who_gave_them() {
        let plan = plan();
        let s1 = Vector3::new(0.1, 0.2, 0.3);
        let (e, line) =
            initial_estimates(&plan, Configuration::FixedCamera, Some((2.5, "--z1-star0")), Some((s1, "--s1-hat0")));
        assert_eq!(e, Estimates { z1_star: 2.5, s1 });
        assert_eq!(line, "ẑ_1*(0) = 2.5000 m: --z1-star0; --s1-hat0");
        // One given, the other from the plan.
        let (e, line) = initial_estimates(&plan, Configuration::FixedCamera, None, Some((s1, "--s1-hat0")));
        assert_eq!((e.z1_star, e.s1), (plan.reference_depth().unwrap(), s1));
        assert!(line.contains(&format!("the plan's reference depth z_1* = {:.4} m; --s1-hat0", e.z1_star)), "{line}");
    }
}
