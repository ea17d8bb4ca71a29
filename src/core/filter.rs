//! A third-order Butterworth low-pass for sampled, vector-valued signals (the paper's
//! noise case, Section VIII: "third-order butterworth low-pass filters with a cutoff
//! frequency of 10 rad/s ... to preprocess the corrupted image data").
//!
//! Discretized by the bilinear transform with the cutoff pre-warped, so the −3 dB point
//! is exactly at the requested cutoff. Owns: filter state. Never touches: I/O.

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FilterError {
    #[error("cutoff {cutoff_rad_s} rad/s must be positive and below the Nyquist rate π/dt = {nyquist} rad/s")]
    BadCutoff { cutoff_rad_s: f64, nyquist: f64 },
    #[error("sample period must be positive, got {0} s")]
    BadPeriod(f64),
}

/// Coefficients of one section in direct form II transposed (a0 = 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Section {
    b: [f64; 3],
    a: [f64; 3],
}

/// 3rd-order Butterworth = a first-order section (pole at −ω_c) cascaded with a
/// second-order section (poles at ω_c e^{±j2π/3}): H(s) = 1 / ((s/ω_c + 1)((s/ω_c)² + s/ω_c + 1)).
#[derive(Clone, Debug, PartialEq)]
pub struct Butterworth3 {
    sections: [Section; 2],
    /// Per channel, per section, two state variables.
    state: Vec<[[f64; 2]; 2]>,
    started: bool,
}

impl Butterworth3 {
    /// A low-pass with cutoff `cutoff_rad_s` for samples every `dt_secs`, on `channels` signals.
    pub fn new(cutoff_rad_s: f64, dt_secs: f64, channels: usize) -> Result<Self, FilterError> {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return Err(FilterError::BadPeriod(dt_secs));
        }
        let nyquist = std::f64::consts::PI / dt_secs;
        if !(cutoff_rad_s.is_finite() && cutoff_rad_s > 0.0 && cutoff_rad_s < nyquist) {
            return Err(FilterError::BadCutoff { cutoff_rad_s, nyquist });
        }
        // s/ω_a = c (1 − z⁻¹)/(1 + z⁻¹), with ω_a pre-warped so that ω_c maps exactly.
        let c = 1.0 / (cutoff_rad_s * dt_secs / 2.0).tan();
        let first = Section { b: [1.0 / (1.0 + c), 1.0 / (1.0 + c), 0.0], a: [1.0, (1.0 - c) / (1.0 + c), 0.0] };
        let a0 = c * c + c + 1.0;
        let second =
            Section { b: [1.0 / a0, 2.0 / a0, 1.0 / a0], a: [1.0, (2.0 - 2.0 * c * c) / a0, (c * c - c + 1.0) / a0] };
        Ok(Self { sections: [first, second], state: vec![[[0.0; 2]; 2]; channels], started: false })
    }

    pub fn channels(&self) -> usize {
        self.state.len()
    }

    /// Filters one sample of every channel. The first sample initializes the state to the
    /// steady state for that input (unit DC gain), so the output does not start from zero.
    pub fn filter(&mut self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.state.len(), "channel count");
        if !self.started {
            self.started = true;
            for (st, &x0) in self.state.iter_mut().zip(x) {
                for (k, s) in self.sections.iter().enumerate() {
                    // y = x0 in steady state: z2 = (b2 − a2) x0, z1 = (b1 − a1) x0 + z2.
                    st[k][1] = (s.b[2] - s.a[2]) * x0;
                    st[k][0] = (s.b[1] - s.a[1]) * x0 + st[k][1];
                }
            }
        }
        let mut out = Vec::with_capacity(x.len());
        for (st, &xi) in self.state.iter_mut().zip(x) {
            let mut v = xi;
            for (k, s) in self.sections.iter().enumerate() {
                let y = s.b[0] * v + st[k][0];
                st[k][0] = s.b[1] * v - s.a[1] * y + st[k][1];
                st[k][1] = s.b[2] * v - s.a[2] * y;
                v = y;
            }
            out.push(v);
        }
        out
    }

    /// Forgets the state (the next sample re-initializes it).
    pub fn reset(&mut self) {
        self.started = false;
        for s in &mut self.state {
            *s = [[0.0; 2]; 2];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steady-state amplitude of the filtered sin(ω t), measured on the last periods.
    fn gain_at(omega: f64, cutoff: f64, dt: f64) -> f64 {
        let mut f = Butterworth3::new(cutoff, dt, 1).unwrap();
        f.filter(&[0.0]);
        let n = ((40.0 * 2.0 * std::f64::consts::PI / omega.min(cutoff)) / dt) as usize + 20000;
        let mut peak: f64 = 0.0;
        for k in 1..n {
            let y = f.filter(&[(omega * k as f64 * dt).sin()])[0];
            if k > n / 2 {
                peak = peak.max(y.abs());
            }
        }
        peak
    }

    #[test]
    fn minus_3db_at_cutoff() {
        let g = gain_at(10.0, 10.0, 1e-3);
        assert!((g - std::f64::consts::FRAC_1_SQRT_2).abs() < 2e-3, "gain at cutoff {g}");
    }

    #[test]
    fn unit_dc_gain() {
        let mut f = Butterworth3::new(10.0, 1.0 / 30.0, 2).unwrap();
        f.filter(&[0.0, 0.0]);
        let mut y = vec![];
        for _ in 0..2000 {
            y = f.filter(&[3.5, -1.0]);
        }
        assert!((y[0] - 3.5).abs() < 1e-9 && (y[1] + 1.0).abs() < 1e-9);
        // And no start-up transient on a constant input.
        let mut f = Butterworth3::new(10.0, 1.0 / 30.0, 1).unwrap();
        for _ in 0..5 {
            assert!((f.filter(&[7.0])[0] - 7.0).abs() < 1e-12);
        }
    }

    #[test]
    fn third_order_roll_off() {
        // −60 dB/decade: one decade above the cutoff the gain is ≈ 10⁻³.
        let g = gain_at(100.0, 10.0, 1e-4);
        assert!(g > 0.8e-3 && g < 1.2e-3, "gain one decade above cutoff {g}");
        let g2 = gain_at(200.0, 10.0, 1e-4);
        let ratio = g / g2; // one octave: 2³ = 8
        assert!((ratio - 8.0).abs() < 0.5, "octave ratio {ratio}");
    }

    #[test]
    fn rejects_cutoff_above_nyquist() {
        assert!(Butterworth3::new(200.0, 1.0 / 30.0, 1).is_err());
        assert!(Butterworth3::new(10.0, 0.0, 1).is_err());
    }
}
