//! Gain sets: K_v, K_ω (diagonal), γ_1 and Γ_2 (diagonal), with the paper's presets.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Control and adaptation gains of (28)–(31) / (47)–(49). Diagonal matrices are stored as
/// their diagonals.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    pub k_v: Vector3<f64>,
    pub k_omega: Vector3<f64>,
    pub gamma1: f64,
    pub gamma2: Vector3<f64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GainsError {
    #[error("gain {name} must be finite and positive, got {value}")]
    NotPositive { name: &'static str, value: f64 },
}

impl Gains {
    /// The noise-free gains (59): K_v = diag{6, 8, 5}, K_ω = diag{0.6, 0.8, 0.7},
    /// γ_1 = 3·10⁻⁶, Γ_2 = 10⁻⁵·diag{4.2, 5.6, 2.8}.
    pub fn paper_noise_free() -> Self {
        Self {
            k_v: Vector3::new(6.0, 8.0, 5.0),
            k_omega: Vector3::new(0.6, 0.8, 0.7),
            gamma1: 3e-6,
            gamma2: Vector3::new(4.2e-5, 5.6e-5, 2.8e-5),
        }
    }

    /// The noise-injected gains (60): K_v = diag{17, 11, 9}, K_ω = diag{0.4, 0.4, 0.4},
    /// γ_1 = 5·10⁻⁷, Γ_2 = 10⁻⁵·diag{2.4, 3.2, 1.6}.
    pub fn paper_noisy() -> Self {
        Self {
            k_v: Vector3::new(17.0, 11.0, 9.0),
            k_omega: Vector3::new(0.4, 0.4, 0.4),
            gamma1: 5e-7,
            gamma2: Vector3::new(2.4e-5, 3.2e-5, 1.6e-5),
        }
    }

    /// Camera-in-hand (our choice; the paper simulates only the fixed camera): K_v, K_ω of
    /// (59) and γ_1 = 10⁻³. Without ŝ_1 the feed-forward ẑ_1* ṗ_ed must be learned by
    /// (49) alone; with γ_1 = 3·10⁻⁶ it would take minutes (measured: 45 px error at 20 s,
    /// against 0.02 px with 10⁻³; see tests/closed_loop_ideal.rs).
    pub fn camera_in_hand() -> Self {
        Self { gamma1: 1e-3, ..Self::paper_noise_free() }
    }

    /// A preset by name: `paper59` / `noise-free`, `paper60` / `noisy`, `in-hand`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper59" | "noise-free" | "59" => Some(Self::paper_noise_free()),
            "paper60" | "noisy" | "60" => Some(Self::paper_noisy()),
            "in-hand" | "camera-in-hand" => Some(Self::camera_in_hand()),
            _ => None,
        }
    }

    /// All gains must be positive (Section V-B).
    pub fn validate(&self) -> Result<(), GainsError> {
        let named = [
            ("k_v[0]", self.k_v.x),
            ("k_v[1]", self.k_v.y),
            ("k_v[2]", self.k_v.z),
            ("k_omega[0]", self.k_omega.x),
            ("k_omega[1]", self.k_omega.y),
            ("k_omega[2]", self.k_omega.z),
            ("gamma1", self.gamma1),
            ("gamma2[0]", self.gamma2.x),
            ("gamma2[1]", self.gamma2.y),
            ("gamma2[2]", self.gamma2.z),
        ];
        for (name, value) in named {
            if !(value.is_finite() && value > 0.0) {
                return Err(GainsError::NotPositive { name, value });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_distinct() {
        assert!(Gains::paper_noise_free().validate().is_ok());
        assert!(Gains::paper_noisy().validate().is_ok());
        assert_ne!(Gains::preset("paper59"), Gains::preset("paper60"));
        assert!(Gains::preset("nope").is_none());
        let mut g = Gains::paper_noise_free();
        g.gamma1 = 0.0;
        assert!(g.validate().is_err());
    }
}
