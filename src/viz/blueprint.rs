//! The viewer's layouts: a run's (the paper's figures), a plan's, `vsplan record`'s, and
//! the 3D view's opening eye.

use super::VizError;
use nalgebra::Vector3;
use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, Spatial3DView, TimePanel, TimeSeriesView,
    Vertical,
};
use rerun::RecordingStream;

use super::APP;
use crate::io::plan::Plan;

pub(super) fn series(name: &str, contents: &[&str]) -> rerun::blueprint::ContainerLike {
    TimeSeriesView::new(name).with_origin("/").with_contents(contents.iter().map(|c| c.to_string())).into()
}

/// Panels for a recording: the layout speaks for itself, start at the end of the data.
pub(super) fn compact(bp: Blueprint) -> Blueprint {
    bp.with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline("time")
                .with_play_state(PlayState::Following),
        )
}

/// A blueprint and where its 3D view's blueprint lives (its properties, such as the eye,
/// are logged below that path).
pub(super) struct Layout {
    pub(super) blueprint: Blueprint,
    pub(super) scene: rerun::EntityPath,
}

/// The camera image above the 3D scene (camera frame = world), and the scene view's path.
pub(super) fn camera_views(
    image_title: &str,
    scene_title: &str,
) -> (rerun::blueprint::ContainerLike, rerun::EntityPath) {
    let scene: rerun::blueprint::ContainerLike = Spatial3DView::new(scene_title).with_origin("world").into();
    let path = match &scene {
        rerun::blueprint::ContainerLike::View(v) => v.blueprint_path(),
        _ => unreachable!("a Spatial3DView converts to ContainerLike::View"),
    };
    (Vertical::new([Spatial2DView::new(image_title).with_origin("world/camera/image").into(), scene]).into(), path)
}

/// Where the 3D view's eye opens: the camera at the origin (RDF: up is −y) and the
/// target at `target` both in view. The eye orbits the middle of the camera–target
/// segment, looking at it nearly side-on and a little from above, about one segment's
/// length away (the viewer's default eye frames the scene's bounding box, whose frustum
/// line makes the target tiny).
pub fn scene_eye(target: &Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    let d = target.norm();
    if !(d.is_finite() && d > 1e-6) {
        return None;
    }
    let forward = target / d;
    let up0 = Vector3::new(0.0, -1.0, 0.0);
    // Up orthogonal to the line of sight; if the target lies straight up or down, any side.
    let up = {
        let u = up0 - forward * forward.dot(&up0);
        if u.norm() > 1e-3 {
            u.normalize()
        } else {
            forward.cross(&Vector3::x()).normalize()
        }
    };
    let side = forward.cross(&up).normalize();
    let look = target / 2.0;
    let eye = look + (forward * -0.1 + up * 0.5 + side * 0.85) * d;
    Some((eye, look, up0))
}

/// Where the target is, in the camera frame, for framing the 3D view: the plan's x_f*
/// when known, else the reference corners' centre at the depth their size implies.
pub(super) fn scene_target(plan: &Plan) -> Vector3<f64> {
    if let Some(x) = plan.reference.x_f_star {
        return x;
    }
    let c = &plan.camera;
    let p = &plan.reference.corners;
    let n = p.len().max(1) as f64;
    let (su, sv) = p.iter().fold((0.0, 0.0), |(a, b), q| (a + q.x, b + q.y));
    let (mu, mv) = (su / n, sv / n);
    let side =
        if p.len() >= 2 { (0..p.len()).map(|i| (p[(i + 1) % p.len()] - p[i]).norm()).sum::<f64>() / n } else { 0.0 };
    let z = if side > 1e-6 { c.fu_px * plan.tag.size_m / side } else { 1.0 };
    Vector3::new((mu - c.u0_px) / c.fu_px * z, (mv - c.v0_px) / c.fv_px * z, z)
}

pub use crate::run::config::Figures;

impl Figures {
    /// Figure numbers of: translation error, rotation error, ẑ_1*, ŝ_1, ω, v.
    fn numbers(self) -> [Option<u32>; 6] {
        match self {
            Figures::NoiseFree => [Some(5), Some(6), Some(7), Some(8), Some(9), Some(10)],
            Figures::Noise => [Some(11), Some(12), Some(13), Some(14), Some(15), Some(16)],
            Figures::CoarseRStar => [Some(17), Some(18), None, None, None, None],
        }
    }
}

pub(super) fn blueprint_run(figures: Option<Figures>) -> Layout {
    let n = figures.map(|f| f.numbers()).unwrap_or([None; 6]);
    let t = |k: usize, title: &str| match n[k] {
        Some(f) => format!("Fig. {f} {title}"),
        None => title.to_string(),
    };
    let (views, scene) = camera_views(
        "camera: current (green), desired (orange), reference (blue), true (gray) corners",
        "3D: camera frustum, target estimate (green), truth (gray), reference (blue)",
    );
    let blueprint = compact(Blueprint::new(Horizontal::new([
        views,
        Vertical::new([
            series(
                &t(0, "translation error e_v u, v (px) — measured; true lighter"),
                &["/signals/e_v/u", "/signals/e_v/v", "/truth/e_v/u", "/truth/e_v/v"],
            ),
            series(
                &t(0, "translation error e_v3 = −ln α_1 — measured; true lighter"),
                &["/signals/e_v/log_alpha", "/truth/e_v/log_alpha"],
            ),
            series(
                &t(1, "rotation error e_ω (rad) — measured; true lighter"),
                &["/signals/e_omega/**", "/truth/e_omega/**"],
            ),
        ])
        .into(),
        Vertical::new([
            series(&t(5, "linear velocity v (m/s)"), &["/command/v/**"]),
            series(&t(4, "angular velocity ω (rad/s)"), &["/command/omega/**"]),
            series(&t(2, "estimate ẑ_1* (m)"), &["/estimate/z1_star"]),
            series(&t(3, "estimates ŝ_1 (m)"), &["/estimate/s1/**"]),
            series(
                "corners: the edge fits' weight (1 refined, 0 libapriltag's), their residual (px)",
                &["/corners/**"],
            ),
        ])
        .into(),
    ])));
    Layout { blueprint, scene }
}

pub(super) fn blueprint_plan() -> Layout {
    let (views, scene) = camera_views(
        "desired image: corners (orange), reference (blue)",
        "3D: camera, desired pose (orange), reference pose (blue)",
    );
    let blueprint = compact(Blueprint::new(Horizontal::new([
        views,
        Vertical::new([
            TimeSeriesView::new("p_ed (Fig. 3)").with_origin("plan/p_ed").into(),
            TimeSeriesView::new("Θ_d (Fig. 4)").with_origin("plan/theta_d").into(),
        ])
        .into(),
    ])));
    Layout { blueprint, scene }
}

pub(super) fn blueprint_record() -> Blueprint {
    compact(Blueprint::new(Vertical::new([
        Spatial2DView::new("recording: the tag's outline when found (green)").with_origin("record/image").into(),
        TimeSeriesView::new("tag found (1) or not (0)").with_origin("record/found").into(),
    ])))
}

/// Sends `bp` (active and default) with, when given, the opening eye of its 3D view.
///
/// Rerun 0.36's Rust blueprint builder cannot set a 3D view's eye, so the blueprint's
/// messages are made on a scratch stream, the `EyeControls3D` property is logged on a
/// blueprint stream of the same id below the view's path (where the viewer looks for
/// view properties), and both go out as one blueprint before its activation.
pub(super) fn send_blueprint(
    rec: &RecordingStream,
    bp: &Blueprint,
    eye: Option<(rerun::EntityPath, (Vector3<f64>, Vector3<f64>, Vector3<f64>))>,
) -> Result<(), VizError> {
    use rerun::external::re_log_types::LogMsg;
    use rerun::external::re_sdk_types::blueprint::archetypes::EyeControls3D;
    let activation = rerun::blueprint::BlueprintActivation { make_active: true, make_default: true };
    let (scratch, storage) = rerun::RecordingStreamBuilder::new(APP).send_properties(false).memory()?;
    bp.send(&scratch, activation)?;
    let mut msgs = Vec::new();
    let mut command = None;
    for m in storage.take() {
        match m {
            LogMsg::BlueprintActivationCommand(c) => command = Some(c),
            m if m.store_id().kind() == rerun::StoreKind::Blueprint => msgs.push(m),
            _ => {}
        }
    }
    drop(scratch);
    let command = command.ok_or_else(|| viz_error!("the blueprint produced no activation"))?;
    if let Some((view, (position, look, up))) = eye {
        let f = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        let (extra, storage) = rerun::RecordingStreamBuilder::new(APP)
            .recording_id(command.blueprint_id.recording_id().clone())
            .blueprint()
            .memory()?;
        extra.set_time_sequence("blueprint", 0);
        extra.log(
            view.join(&rerun::EntityPath::from_single_string("EyeControls3D")),
            &EyeControls3D::new().with_position(f(position)).with_look_target(f(look)).with_eye_up(f(up)),
        )?;
        msgs.extend(storage.take().into_iter().filter(|m| !matches!(m, LogMsg::SetStoreInfo(_))));
        drop(extra);
    }
    rec.send_blueprint(msgs, command);
    Ok(())
}
