//! What a run measured: counts, the error RMS, latency and stage profiles, the summary
//! printed and written at its end.

use std::time::Duration;

use crate::run::record::{FrameRecord, Status};
use crate::vision::tag::FoundBy;

use super::Stage;

/// Running sums for an RMS of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°).
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrorRms {
    pub px2: f64,
    pub w2: f64,
    pub n: u64,
}

impl ErrorRms {
    pub fn add(&mut self, e_v: &nalgebra::Vector3<f64>, e_omega: &nalgebra::Vector3<f64>) {
        self.px2 += e_v.xy().norm_squared();
        self.w2 += e_omega.norm_squared();
        self.n += 1;
    }
    /// (px, °), None without samples.
    pub fn rms(&self) -> Option<(f64, f64)> {
        (self.n > 0).then(|| ((self.px2 / self.n as f64).sqrt(), (self.w2 / self.n as f64).sqrt().to_degrees()))
    }
}

/// Per-stage cost of a run.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    /// Waiting for the next frame (decoder slower than the command's path).
    pub wait: Stage,
    /// Rendering (synthetic) — on the command's path.
    pub render: Stage,
    pub detect_window: Stage,
    pub detect_full: Stage,
    /// Measure + control + the plant step (synthetic).
    pub control: Stage,
    /// Of `control`: the hold's correction and the limits, on measured frames.
    pub hold_limits: Stage,
    /// Handing the record to the sinks (with any wait for the logger).
    pub handoff: Stage,
    /// Waiting for the Rerun logger to take a frame (a recorded source, whose recording
    /// holds every frame: the run goes at the logger's pace), on the frames that waited.
    pub viz_wait: Stage,
    /// Decoding + gray conversion, on the decoder's thread.
    pub decode: Stage,
    pub jsonl: Stage,
    pub viz: Stage,
    /// The rosbag2 writer (its thread).
    pub bag: Stage,
}

impl Profile {
    /// Every stage: its key (in `--stats`), what it is, its times.
    pub fn stages(&self) -> [(&'static str, &'static str, &Stage); 12] {
        [
            ("decode", "decode + gray (decoder thread)", &self.decode),
            ("wait", "wait for a frame", &self.wait),
            ("render", "render (synthetic)", &self.render),
            ("detect_window", "detect, window", &self.detect_window),
            ("detect_full", "detect, full frame", &self.detect_full),
            ("control", "measure + control (+ plant)", &self.control),
            ("hold_limits", "  of it, hold correction + limits", &self.hold_limits),
            ("handoff", "hand-off to the sinks", &self.handoff),
            ("viz_wait", "  of it, wait for the Rerun logger", &self.viz_wait),
            ("jsonl", "JSON lines (writer thread)", &self.jsonl),
            ("viz", "Rerun (logger thread)", &self.viz),
            ("bag", "rosbag2 (writer thread)", &self.bag),
        ]
    }
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub frames: u64,
    pub lost: u64,
    pub found_by_window: u64,
    pub found_full: u64,
    /// Frames the live feed dropped (a newer one was there first).
    pub dropped: u64,
    /// Images not logged because the logger was behind (live sources only).
    pub images_skipped: u64,
    pub interrupted: bool,
    /// Frames that could not be read or decoded (each also counted as lost).
    pub unreadable: u64,
    pub first_unreadable: Option<String>,
    /// Lost frames on which the last command was held (`--hold-frames`).
    pub holding: u64,
    /// Frames while disabled from outside (zero commands; not counted as lost).
    pub paused: u64,
    /// Frames held (as when disabled) while MoveIt Servo reported a halt.
    pub servo_halted: u64,
    /// Frames held (as when disabled) while the transform the command frame needs was not in TF.
    pub mount_awaited: u64,
    /// Stalls of a live source (each one record, counted as lost).
    pub stalls: u64,
    /// Restarts asked for from outside.
    pub restarts: u64,
    /// Frames after the plan's end (the desired held at its final value).
    pub past_plan_end: u64,
    /// Frames whose time step was bounded (non-positive, or a gap of many periods).
    pub dt_bounded: u64,
    pub measured: ErrorRms,
    pub truth: ErrorRms,
    /// Final ‖e_v(u,v)‖ (px), ‖e_ω‖ (rad) of the last tracked frame, and its frame.
    pub last_tracked: Option<(u64, f64, f64)>,
    pub last_truth: Option<(f64, f64)>,
    /// Decoded → command handed to the sinks, µs: frames found in the window, and the others.
    pub latency_window_us: Vec<f32>,
    pub latency_full_us: Vec<f32>,
    /// Decoded → JSON line written, µs.
    pub latency_written_us: Vec<f32>,
    /// First frame requested → sinks finished.
    pub wall: Duration,
    pub profile: Profile,
    pub sink_errors: Vec<String>,
    /// The run ended because the reader of the JSON lines went away (a broken pipe).
    pub reader_gone: bool,
    /// Output files that stopped before the run's end (each also in `sink_errors`).
    pub files_cut: Vec<String>,
    /// The recording was closed before the run's end, whole (its disk about to fill).
    pub recording_closed: bool,
}

impl Summary {
    /// Counts one frame's record into the sums (`latency`: decoded → command handed over, µs).
    pub(super) fn count(&mut self, record: &FrameRecord, latency: f32) {
        self.frames += 1;
        match record.found_by {
            Some(FoundBy::Window) => {
                self.found_by_window += 1;
                self.latency_window_us.push(latency);
            }
            Some(FoundBy::Full) => {
                self.found_full += 1;
                self.latency_full_us.push(latency);
            }
            // An unreadable frame: nothing was searched.
            None => {}
        }
        if record.status == Status::Paused {
            self.paused += 1;
        } else if record.status != Status::Tracking {
            self.lost += 1;
        }
        if record.status == Status::Holding {
            self.holding += 1;
        }
        if record.past_plan_end {
            self.past_plan_end += 1;
        }
        if record.dt_bounded.is_some() {
            self.dt_bounded += 1;
        }
        if let (Some(ev), Some(ew)) = (record.e_v, record.e_omega) {
            self.measured.add(&ev, &ew);
            self.last_tracked = Some((record.frame, ev.xy().norm(), ew.norm()));
        }
        if let Some(t) = &record.truth {
            self.truth.add(&t.e_v, &t.e_omega);
            self.last_truth = Some((t.e_v.xy().norm(), t.e_omega.norm()));
        }
    }
}

/// The `p`-quantile (0..1) of `v`, None when empty.
pub fn percentile(v: &[f32], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f32::total_cmp);
    Some(s[((s.len() - 1) as f64 * p).round() as usize] as f64)
}

impl Summary {
    pub fn frames_per_sec(&self) -> f64 {
        self.frames as f64 / self.wall.as_secs_f64().max(1e-9)
    }
}

/// The summary in words and numbers.
impl Summary {
    /// The summary as the `--stats` file holds it.
    pub fn to_json(&self) -> serde_json::Value {
        let s = self;
        let q = |v: &[f32]| serde_json::json!({"p50_us": percentile(v, 0.5), "p99_us": percentile(v, 0.99), "max_us": percentile(v, 1.0), "frames": v.len()});
        let profile: serde_json::Map<String, serde_json::Value> = s
            .profile
            .stages()
            .into_iter()
            .map(|(key, _, st)| (key.to_string(), serde_json::json!({"mean_us": st.mean_us(), "count": st.count})))
            .collect();
        serde_json::json!({
            "frames": s.frames, "lost": s.lost, "dropped": s.dropped, "found_by_window": s.found_by_window, "found_full": s.found_full,
            "frames_per_sec": s.frames_per_sec(), "wall_secs": s.wall.as_secs_f64(), "interrupted": s.interrupted, "stopped_by": crate::run::stop::signal_name(),
            "unreadable": s.unreadable, "paused": s.paused, "servo_halted": s.servo_halted, "mount_awaited": s.mount_awaited, "stalls": s.stalls, "restarts": s.restarts, "images_skipped": s.images_skipped, "holding": s.holding, "past_plan_end": s.past_plan_end, "dt_bounded": s.dt_bounded,
            "latency_window": q(&s.latency_window_us), "latency_full": q(&s.latency_full_us), "latency_written": q(&s.latency_written_us),
            "profile": profile,
        })
    }

    /// The one-line summary: frames, errors (measured and true), speed, latency.
    pub fn line(&self) -> String {
        let s = self;
        let stopped = match (s.interrupted, crate::run::stop::signal_name()) {
            (true, Some(sig)) => format!(" (interrupted by {sig})"),
            (true, None) => " (interrupted)".to_string(),
            _ => String::new(),
        };
        let gone = if s.reader_gone { " (ended: the reader of the JSON lines went away)" } else { "" };
        let mut out = format!("{} frames, {} lost{stopped}{gone}", s.frames, s.lost);
        if s.unreadable > 0 {
            out += &format!(" ({} unreadable)", s.unreadable);
        }
        if s.stalls > 0 {
            out += &format!(", {} stalls of the source (zero commands meanwhile)", s.stalls);
        }
        if s.paused > 0 {
            out += &format!(", {} paused (disabled from outside)", s.paused);
        }
        if s.servo_halted > 0 {
            out += &format!(", {} held while MoveIt Servo halted", s.servo_halted);
        }
        if s.mount_awaited > 0 {
            out += &format!(", {} held waiting for the mount from TF", s.mount_awaited);
        }
        if s.restarts > 0 {
            out += &format!(", {} restarts", s.restarts);
        }
        if s.holding > 0 {
            out += &format!(", last command held on {} lost frames", s.holding);
        }
        if s.dropped > 0 {
            out += &format!(", {} dropped (live: newer frame first)", s.dropped);
        }
        if s.images_skipped > 0 {
            out += &format!(", {} images not logged (the Rerun logger was behind)", s.images_skipped);
        }
        if s.past_plan_end > 0 {
            out += &format!(", {} past the plan's end (desired held at its final value)", s.past_plan_end);
        }
        if s.dt_bounded > 0 {
            out += &format!(", time step bounded on {} frames (see dt_bounded)", s.dt_bounded);
        }
        match (s.last_tracked, s.measured.rms()) {
            (Some((frame, px, w)), Some((rms_px, rms_w))) => {
                out += &format!("; final |e_v(u,v)| = {px:.3} px, |e_ω| = {:.3}° (frame {frame}); RMS |e_v(u,v)| = {rms_px:.3} px, RMS |e_ω| = {rms_w:.3}°", w.to_degrees());
            }
            _ => out += "; no frame tracked (no error to report)",
        }
        if let (Some((px, w)), Some((r_px, r_w))) = (s.last_truth, s.truth.rms()) {
            out += &format!(
                "; truth: final |e_v(u,v)| = {px:.3} px, |e_ω| = {:.3}°, RMS {r_px:.3} px, {r_w:.3}°",
                w.to_degrees()
            );
        }
        out += &format!("; {:.1} frames/s", s.frames_per_sec());
        if s.found_by_window + s.found_full > 0 {
            out += &format!("; tag found in the window in {} of {} frames", s.found_by_window, s.frames);
        }
        out += &format!(
            "; decoded→command p50/p99 {}/{} ms (window)",
            ms(percentile(&s.latency_window_us, 0.5)),
            ms(percentile(&s.latency_window_us, 0.99))
        );
        if !s.latency_full_us.is_empty() {
            out += &format!(
                ", {}/{} ms (full frame)",
                ms(percentile(&s.latency_full_us, 0.5)),
                ms(percentile(&s.latency_full_us, 0.99))
            );
        }
        out
    }

    /// Mean cost per frame of each stage, and the latencies (`--profile`).
    pub fn profile_text(&self) -> String {
        let s = self;
        let mut out = String::from("vsrun: profile (mean per call × calls)\n");
        for (_, name, st) in s.profile.stages() {
            out += &format!("  {name:<34} {:>9.1} µs × {}\n", st.mean_us(), st.count);
        }
        let q = |v: &[f32]| {
            format!(
                "p50 {} ms, p99 {} ms, max {} ms ({} frames)",
                ms(percentile(v, 0.5)),
                ms(percentile(v, 0.99)),
                ms(percentile(v, 1.0)),
                v.len()
            )
        };
        out += &format!("  decoded → command, window:     {}\n", q(&s.latency_window_us));
        out += &format!("  decoded → command, full frame: {}\n", q(&s.latency_full_us));
        out += &format!("  decoded → JSON line written:   {}", q(&s.latency_written_us));
        out
    }
}

/// Microseconds as milliseconds with three decimals, "–" for none.
fn ms(us: Option<f64>) -> String {
    us.map(|u| format!("{:.3}", u / 1000.0)).unwrap_or_else(|| "–".into())
}
