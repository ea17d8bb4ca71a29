//! vsrun — run the adaptive visual servo tracking controller of Chen et al. (2005) on a
//! current image stream against a plan, streaming everything to Rerun and the commands as
//! JSON lines. The configuration and what it builds are the library's
//! ([`vservo::run::config::RunConfig`]); this binary parses it, says what the run does and
//! what it did, and exits with the failure's code.

mod common;

use clap::Parser;
use common::{bad, runtime, Failure};
use vservo::core::hold::Hold;
use vservo::io::notice::Notices;
use vservo::io::plan::Plan;
use vservo::run::config::{ConfigError, RunConfig};
use vservo::run::pipeline::{Outputs, Pipeline, Remote, Summary};
use vservo::run::step::Runner;
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::track::{Tracker, TrackerConfig};
use vservo::viz;

#[derive(Parser, Debug)]
#[command(
    name = "vsrun",
    version,
    allow_negative_numbers = true,
    about = "Track a prerecorded desired image trajectory with the adaptive homography-based visual servo controller",
    long_about = "Track a prerecorded desired image trajectory (a plan from `vsplan fit`) with the adaptive \
homography-based visual servo controller of Chen, Dawson, Dixon and Behal (2005).\n\n\
Per frame: the tag's corners p_i, the homography G against the reference (15) and its decomposition, \
the errors e_v = p_e − p_ed (16) and e_ω = Θ − Θ_d (18), the commanded velocities (fixed camera: ω_e (28), \
v_e (29); camera-in-hand: ω_c (47), v_c (48)) and the adaptive estimates ẑ_1* (30)/(49), ŝ_1 (31).\n\n\
Exactly one source: --video, --images, --bag (a rosbag2), --camera, --ros2-image or --synthetic (which renders the plant's \
pose and closes the loop through images). With --ros2-image or --ros2-twist vsrun is a ROS 2 node (no ROS \
installation needed): twists out to MoveIt Servo, records on ~/record, services ~/set_enabled and ~/restart.\n\n\
Ctrl-C, SIGTERM and SIGHUP end the run after the frame in hand: the JSON lines end on a whole record and \
the recording is complete (a second signal ends at once). Exit codes: 0 done (also when stopped by a \
signal), 1 runtime failure (no frame readable, a sink failed to open, a required viewer absent), 2 bad input."
)]
struct Args {
    #[command(flatten)]
    config: RunConfig,
}

/// A configuration's failure with its exit code.
fn failed(e: ConfigError) -> Failure {
    if e.is_bad_input() {
        bad(e)
    } else {
        runtime(e)
    }
}

/// Says a step's notes on stderr ("warning: …" ones as warnings).
fn say(notes: impl IntoIterator<Item = String>) {
    for n in notes {
        eprintln!("vsrun: {n}");
    }
}

fn run(a: RunConfig) -> Result<(), Failure> {
    a.check_flags().map_err(failed)?;
    let frames = a.robot_frames().map_err(failed)?;
    let plan = Plan::load(&a.plan).map_err(bad)?;
    let gains = a.gains(&plan).map_err(failed)?;
    let limits = a.accel_limits(gains.auto_limits);
    a.check_numbers().map_err(failed)?;
    let duration = a.duration(&plan);
    let start = a.start(&plan).map_err(failed)?;
    say(start.notes.iter().map(|n| format!("warning: {n}")));
    let notices = Notices::new(|n| eprintln!("vsrun: {n}"));
    let mut node = a.ros2_node(notices).map_err(failed)?;
    let (input, notes) = a.open_input(&plan, &start, &frames, duration, node.as_mut()).map_err(failed)?;
    say(notes);
    let det = TagDetector::new(DetectorConfig {
        family: plan.tag.family,
        tag_id: plan.tag.id,
        camera: Some(plan.camera),
        subpixel_edges: !a.diagnostics.no_edge_fit,
        ..Default::default()
    })
    .map_err(bad)?;
    let tracker = Tracker::new(det, TrackerConfig { enabled: !a.diagnostics.no_track, ..Default::default() });
    let initial = a.initial_estimates(&plan, frames.configuration).map_err(failed)?;
    // Said once the first frame is in (a run that fails before it says only why).
    let hold_line = match frames.hold {
        Hold::Spatial => "spatial: the command corrected for a twist kept in fixed outer axes until the next frame",
        Hold::None => "none: the continuous-time law as written, uncorrected for the hold",
        _ => "body: the command corrected for a twist kept in the moving body's axes until the next frame",
    };
    let gate_line = match gains.gate {
        Some(g) => {
            format!("gated by the error (|e_v| {:.1} px, |e_ω| {} rad: rates ×½ there)", g.e_v_px, g.e_omega_rad)
        }
        None => "at the laws' own rates (no gate)".to_string(),
    };
    let mut intro = Some(format!(
        "vsrun: {}\nvsrun: initial estimates {}\nvsrun: hold {hold_line}\nvsrun: adaptation {gate_line}\nvsrun: {}",
        gains.line,
        initial.from,
        a.limits_line(&limits)
    ));
    let settings = a.settings(&frames, &gains, limits, initial);
    let jsonl = a.jsonl_output().map_err(failed)?;
    let (viz, notes) =
        viz::run_logger(&a, &plan, &input).map_err(|e| if e.is_bad_input() { bad(e) } else { runtime(e) })?;
    say(notes);
    let mut outputs = Outputs {
        jsonl,
        viz,
        image_fps: a.outputs.image_fps,
        max_backlog: 8,
        log_fps: a.log_fps(),
        ..Default::default()
    };
    outputs.bag = a.bag_output(&plan, frames.command_frame, &input).map_err(failed)?;
    let remote = std::sync::Arc::new(Remote::default());
    if let Some(node) = node {
        let (sink, notes) = a.ros2_outputs(node, &frames, remote.clone()).map_err(failed)?;
        say(notes);
        outputs.commands.push(sink);
    }
    let stop = vservo::run::stop::install()
        .map_err(|e| runtime(anyhow::anyhow!("cannot install the signal handlers: {e}")))?;
    let truth = start.plan_scenario.map(|_| start.scenario);
    let mut pipeline = Pipeline {
        tracker,
        runner: Runner::new(plan, settings),
        scenario: truth,
        duration_secs: duration,
        remote: Some(remote),
    };
    let progress = common::progress(input.len_hint());
    let mut warned = 0u32;
    let sum = pipeline.run(input, outputs, stop, |r| {
        // A line on stderr, above the progress bar when there is one.
        let tell = |m: String| match &progress {
            Some(p) => p.println(m),
            None => eprintln!("{m}"),
        };
        if let Some(m) = intro.take() {
            tell(m);
        }
        if r.unreadable {
            warned += 1;
            match warned {
                1..=5 => tell(format!(
                    "vsrun: warning: {} (a lost frame)",
                    r.reason.as_deref().unwrap_or("frame unreadable")
                )),
                6 => tell("vsrun: warning: more unreadable frames (counted in the summary)".to_string()),
                _ => {}
            }
        }
        if r.stalled {
            tell(format!(
                "vsrun: warning: {}; the camera stalled: commands are zero until frames come back",
                r.reason.as_deref().unwrap_or("no frame")
            ));
        } else if let Some(s) = r.after_stall_secs {
            tell(format!("vsrun: frames again after a stall of {s:.2} s (frame {})", r.frame));
        }
        if let Some(w) = &r.warning {
            tell(format!("vsrun: warning: {w}"));
        }
        if let Some(p) = &progress {
            p.inc(1);
        }
    });
    if let Some(p) = progress {
        p.finish_and_clear();
    }
    let sum = sum.map_err(|e| {
        if e.is_other_camera() {
            bad(anyhow::Error::new(e).context(format!("--plan {}", a.plan.display())))
        } else if e.is_bad_input() {
            bad(e)
        } else {
            runtime(e)
        }
    })?;
    report(&a, sum)
}

/// What the run did, on stderr (and --stats); a file cut short is a runtime failure.
fn report(a: &RunConfig, sum: Summary) -> Result<(), Failure> {
    let mut sum = sum;
    if let Some(p) = &a.outputs.save {
        // The recording's writer does not report a full disk; a disk left full does. The
        // logger closes the recording itself before the disk fills; a disk that filled faster
        // than it looks (another writer) is caught here.
        if let Some(free) = vservo::io::disk::free_bytes(p).filter(|&f| f < 1 << 20 && !sum.recording_closed) {
            // Looked at, not guessed: a recording that ends with its footer is whole.
            let whole = viz::ends_with_rrd_footer(p).unwrap_or(false);
            let state = if whole { "it ends with its footer" } else { "it lacks its footer: cut" };
            sum.sink_errors
                .push(format!("Rerun: {}: its filesystem is full ({free} bytes free): {state}", p.display()));
            if !whole {
                sum.files_cut.push(format!("the recording {}", p.display()));
            }
        }
    }
    for e in &sum.sink_errors {
        eprintln!("vsrun: warning: {e}");
    }
    eprintln!("vsrun: {}", sum.line());
    if a.diagnostics.profile {
        eprintln!("{}", sum.profile_text());
    }
    if let Some(p) = &a.outputs.stats {
        std::fs::write(p, serde_json::to_string_pretty(&sum.to_json()).map_err(runtime)?)
            .map_err(|e| runtime(anyhow::anyhow!("{}: {e}", p.display())))?;
    }
    if !sum.files_cut.is_empty() {
        // Every command was issued; what was written stopped early: a runtime failure.
        return Err(runtime(anyhow::anyhow!(
            "{} stopped before the run's end (see the warnings above)",
            sum.files_cut.join(" and ")
        )));
    }
    Ok(())
}

fn main() {
    common::exit_with("vsrun", run(Args::parse().config))
}
