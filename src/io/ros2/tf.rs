//! The transforms of TF (`/tf_static` and `/tf`, `tf2_msgs/msg/TFMessage`) as a tree, and the
//! transform between two of its frames.
//!
//! As tf2 has it: each `geometry_msgs/TransformStamped` gives the pose of `child_frame_id` in
//! `header.frame_id` (its parent); a frame has one parent; frame names are compared without a
//! leading `/`. `/tf_static` is published reliable and transient local (a late subscriber
//! gets it), `/tf` reliable and volatile at the robot's rate. vservo keeps the newest of each
//! edge (no interpolation in time: the newest pose of a moving arm is a frame period old at
//! most).

use std::collections::HashMap;

use nalgebra::Isometry3;

use super::msg::TransformStamped;

/// One edge of the tree: the child's pose in its parent.
#[derive(Clone, Debug)]
struct Edge {
    parent: String,
    parent_from_child: Isometry3<f64>,
    /// From `/tf_static`.
    is_static: bool,
}

/// The newest transform of every frame to its parent.
#[derive(Clone, Debug, Default)]
pub struct TfTree {
    edges: HashMap<String, Edge>,
}

/// A frame's name as tf2 compares it.
pub fn frame_name(s: &str) -> &str {
    s.trim_start_matches('/')
}

/// A transform found: `target_from_source`, and whether every edge of it is static.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Found {
    pub target_from_source: Isometry3<f64>,
    pub is_static: bool,
}

impl TfTree {
    /// Takes in a message's transforms; returns how many were usable (a quaternion of zero
    /// length, a frame its own parent or an empty name are left out).
    pub fn insert(&mut self, transforms: &[TransformStamped], is_static: bool) -> usize {
        let mut n = 0;
        for t in transforms {
            let (parent, child) = (frame_name(&t.header.frame_id), frame_name(&t.child_frame_id));
            if parent.is_empty() || child.is_empty() || parent == child {
                continue;
            }
            let Some(iso) = t.transform.isometry() else { continue };
            self.edges
                .insert(child.to_string(), Edge { parent: parent.to_string(), parent_from_child: iso, is_static });
            n += 1;
        }
        n
    }

    /// The chain from `frame` up to its root: (root, root_from_frame, all static). A loop in
    /// the tree (a frame its own ancestor) ends the walk after 1000 steps, as no tree.
    fn to_root(&self, frame: &str) -> Option<(String, Isometry3<f64>, bool, Vec<String>)> {
        let mut at = frame.to_string();
        let mut root_from = Isometry3::identity();
        let mut all_static = true;
        let mut path = vec![at.clone()];
        for _ in 0..1000 {
            match self.edges.get(&at) {
                None => return Some((at, root_from, all_static, path)),
                Some(e) => {
                    root_from = e.parent_from_child * root_from;
                    all_static &= e.is_static;
                    at = e.parent.clone();
                    path.push(at.clone());
                }
            }
        }
        None
    }

    /// `target_from_source` (a point in `source`'s frame, expressed in `target`'s), if both
    /// frames are in one tree.
    pub fn lookup(&self, target: &str, source: &str) -> Option<Found> {
        let (target, source) = (frame_name(target), frame_name(source));
        if target == source {
            return Some(Found { target_from_source: Isometry3::identity(), is_static: true });
        }
        let (root_s, _, _, path_s) = self.to_root(source)?;
        let (root_t, _, _, path_t) = self.to_root(target)?;
        if root_s != root_t {
            return None;
        }
        // The lowest common ancestor: the first frame of the source's path on the target's.
        let common = path_s.iter().find(|f| path_t.contains(f))?.clone();
        let (up_s, st_s) = self.up_to(source, &common)?;
        let (up_t, st_t) = self.up_to(target, &common)?;
        Some(Found { target_from_source: up_t.inverse() * up_s, is_static: st_s && st_t })
    }

    /// `ancestor_from_frame` along the chain, and whether it is all static.
    fn up_to(&self, frame: &str, ancestor: &str) -> Option<(Isometry3<f64>, bool)> {
        let mut at = frame;
        let mut from = Isometry3::identity();
        let mut all_static = true;
        for _ in 0..1000 {
            if at == ancestor {
                return Some((from, all_static));
            }
            let e = self.edges.get(at)?;
            from = e.parent_from_child * from;
            all_static &= e.is_static;
            at = &e.parent;
        }
        None
    }

    /// Whether a frame is in the tree at all (as a child or a parent).
    pub fn knows(&self, frame: &str) -> bool {
        let f = frame_name(frame);
        self.edges.contains_key(f) || self.edges.values().any(|e| e.parent == f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros2::msg::{Header, Transform};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn edge(parent: &str, child: &str, iso: Isometry3<f64>) -> TransformStamped {
        TransformStamped {
            header: Header { frame_id: parent.into(), ..Default::default() },
            child_frame_id: child.into(),
            transform: Transform::from_isometry(&iso),
        }
    }

    fn iso(t: [f64; 3], axis: [f64; 3]) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(axis[0], axis[1], axis[2])),
        )
    }

    #[test]
    fn lookups_compose_the_chain_both_ways_and_across_branches() {
        let (b_s, s_c, b_t) = (
            iso([1.0, 0.0, 0.5], [0.0, 0.0, 0.3]),
            iso([0.0, 0.1, 0.0], [-1.5, 0.0, 0.0]),
            iso([0.3, 0.2, 0.9], [0.1, 0.2, 0.3]),
        );
        let mut tf = TfTree::default();
        assert_eq!(tf.insert(&[edge("/base_link", "stand", b_s), edge("stand", "camera_optical_frame", s_c)], true), 2);
        assert_eq!(tf.insert(&[edge("base_link", "tool0", b_t)], false), 1);
        let f = tf.lookup("base_link", "camera_optical_frame").unwrap();
        assert!((f.target_from_source.to_homogeneous() - (b_s * s_c).to_homogeneous()).norm() < 1e-12);
        assert!(f.is_static);
        let back = tf.lookup("camera_optical_frame", "base_link").unwrap();
        assert!((back.target_from_source.to_homogeneous() - (b_s * s_c).inverse().to_homogeneous()).norm() < 1e-12);
        // Across branches: tool0 ← camera through base_link, not static (tool0 is on /tf).
        let tc = tf.lookup("tool0", "camera_optical_frame").unwrap();
        assert!((tc.target_from_source.to_homogeneous() - (b_t.inverse() * b_s * s_c).to_homogeneous()).norm() < 1e-12);
        assert!(!tc.is_static);
        assert!(tf.lookup("base_link", "nowhere").is_none());
        assert!(tf.knows("stand") && !tf.knows("nowhere"));
        // A newer edge replaces the older one.
        let moved = iso([0.4, 0.2, 0.9], [0.1, 0.2, 0.3]);
        tf.insert(&[edge("base_link", "tool0", moved)], false);
        let t = tf.lookup("base_link", "tool0").unwrap().target_from_source;
        assert!((t.translation.vector.x - 0.4).abs() < 1e-12);
        // Unusable transforms are left out.
        let mut bad = edge("a", "b", b_s);
        bad.transform.rotation.w = 0.0;
        bad.transform.rotation.z = 0.0;
        bad.transform.rotation.x = 0.0;
        bad.transform.rotation.y = 0.0;
        assert_eq!(tf.insert(&[bad, edge("c", "c", b_s), edge("", "d", b_s)], false), 0);
    }
}
