//! Humble's graph on the wire: `ros_discovery_info` with 24-byte GIDs.
//!
//! Every ROS 2 participant publishes on the DDS topic `ros_discovery_info`
//! (`rmw_dds_common/msg/ParticipantEntitiesInfo`: its GID and, per node, the name, namespace
//! and the GIDs of the node's readers and writers); graph tools (`ros2 node list`,
//! `ros2 topic info -v`) name endpoints from it. rmw_dds_common's `Gid.msg` is
//! `uint8[24] data` up to Humble and `uint8[16] data` from Iron on: a fixed array, so the two
//! layouts do not decode as each other.
//!
//! ros2-client 0.12 fixes the GID's size when it is compiled (its `Gid` is
//! `[u8; GID_LENGTH]`, 24 bytes under its `humble` feature, 16 under `iron` and later; vservo
//! enables `jazzy`), and its context always publishes its own `ros_discovery_info` with that
//! layout: the choice cannot be made at run time inside it. So with `--ros2-distro humble`
//! (or `ROS_DISTRO=humble`) vservo publishes a second sample stream on the same topic from
//! the same participant, with Humble's layout: the same participant and node, the same
//! endpoints, each 16-byte GUID followed by 8 zero bytes, as Humble's rmw implementations
//! fill a GID (the GUID, then zeros). A Humble reader takes its own layout from that writer;
//! the 16-byte samples of the other writer do not decode as Humble's type and are dropped.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use ros2_client::builtin_topics::ros_discovery;
use ros2_client::dds::rustdds::TopicKind;
use ros2_client::Context;
use serde::{Deserialize, Serialize};

use super::msg::{from_cdr, to_cdr};
use super::Ros2Error;

/// rmw_dds_common/msg/Gid as Humble has it (`uint8[24] data`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Gid24 {
    pub data: [u8; 24],
}

/// rmw_dds_common/msg/NodeEntitiesInfo with Humble's GIDs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeEntitiesInfo24 {
    pub node_namespace: String,
    pub node_name: String,
    pub reader_gid_seq: Vec<Gid24>,
    pub writer_gid_seq: Vec<Gid24>,
}

/// rmw_dds_common/msg/ParticipantEntitiesInfo with Humble's GIDs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParticipantEntitiesInfo24 {
    pub gid: Gid24,
    pub node_entities_info_seq: Vec<NodeEntitiesInfo24>,
}

/// The same messages with Iron's and later 16-byte GIDs (as ros2-client writes them).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeEntitiesInfo16 {
    pub node_namespace: String,
    pub node_name: String,
    pub reader_gid_seq: Vec<[u8; 16]>,
    pub writer_gid_seq: Vec<[u8; 16]>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParticipantEntitiesInfo16 {
    pub gid: [u8; 16],
    pub node_entities_info_seq: Vec<NodeEntitiesInfo16>,
}

/// A 16-byte GID as Humble's 24: the GUID, then 8 zero bytes.
pub fn gid24(g: &[u8; 16]) -> Gid24 {
    let mut data = [0u8; 24];
    data[..16].copy_from_slice(g);
    Gid24 { data }
}

impl From<&ParticipantEntitiesInfo16> for ParticipantEntitiesInfo24 {
    fn from(p: &ParticipantEntitiesInfo16) -> Self {
        Self {
            gid: gid24(&p.gid),
            node_entities_info_seq: p
                .node_entities_info_seq
                .iter()
                .map(|n| NodeEntitiesInfo24 {
                    node_namespace: n.node_namespace.clone(),
                    node_name: n.node_name.clone(),
                    reader_gid_seq: n.reader_gid_seq.iter().map(gid24).collect(),
                    writer_gid_seq: n.writer_gid_seq.iter().map(gid24).collect(),
                })
                .collect(),
        }
    }
}

/// What the context announces now, in Humble's layout (through its own CDR encoding, so
/// that nothing of ros2-client's private fields is assumed but their order on the wire).
pub fn humble_info(context: &Context) -> Result<ParticipantEntitiesInfo24, String> {
    let bytes = to_cdr(&context.participant_entities_info());
    let p: ParticipantEntitiesInfo16 = from_cdr(&bytes)?;
    Ok((&p).into())
}

/// Publishes Humble's `ros_discovery_info` whenever the node's endpoints change (checked
/// every 200 ms), until dropped.
pub struct HumbleAnnouncer {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl HumbleAnnouncer {
    pub fn start(context: &Context) -> Result<Self, Ros2Error> {
        fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> Ros2Error {
            let what = what.to_string();
            move |e| Ros2Error::Dds { what, why: format!("{e:?}") }
        }
        let participant = context.domain_participant();
        let topic = participant
            .create_topic(
                ros_discovery::TOPIC_NAME.to_string(),
                ros_discovery::TYPE_NAME.to_string(),
                &ros_discovery::QOS_PUB,
                TopicKind::NoKey,
            )
            .map_err(err("create Humble's ros_discovery_info"))?;
        let publisher = participant.create_publisher(&ros_discovery::QOS_PUB).map_err(err("publish Humble's graph"))?;
        let writer = publisher
            .create_datawriter_no_key_cdr::<ParticipantEntitiesInfo24>(&topic, None)
            .map_err(err("write Humble's ros_discovery_info"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let (flag, context) = (stop.clone(), context.clone());
        let thread = std::thread::Builder::new()
            .name("vservo-ros2-humble".into())
            .spawn(move || {
                let mut last: Option<ParticipantEntitiesInfo24> = None;
                while !flag.load(Ordering::SeqCst) {
                    if let Ok(info) = humble_info(&context) {
                        if last.as_ref() != Some(&info) && writer.write(info.clone(), None).is_ok() {
                            last = Some(info);
                        }
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
            })
            .map_err(|e| Ros2Error::Dds { what: "start Humble's graph thread".into(), why: e.to_string() })?;
        Ok(Self { stop, thread: Some(thread) })
    }
}

impl Drop for HumbleAnnouncer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn humbles_layout_is_the_guid_and_eight_zeros_each_as_gid_msg_says() {
        let g: [u8; 16] = std::array::from_fn(|i| i as u8 + 1);
        let p16 = ParticipantEntitiesInfo16 {
            gid: g,
            node_entities_info_seq: vec![NodeEntitiesInfo16 {
                node_namespace: "/".into(),
                node_name: "vservo".into(),
                reader_gid_seq: vec![],
                writer_gid_seq: vec![g],
            }],
        };
        let b16 = to_cdr(&p16);
        let b24 = to_cdr(&ParticipantEntitiesInfo24::from(&p16));
        // Gid.msg is a fixed array: no length before it. Humble: 24 bytes, the last 8 zero.
        assert_eq!(&b24[4..20], &g);
        assert_eq!(&b24[20..28], &[0u8; 8]);
        assert_eq!(&b16[4..20], &g);
        // Then the node sequence's length (1) and the namespace "/" (length 2, "/\0").
        assert_eq!(&b24[28..32], &1u32.to_le_bytes());
        assert_eq!(&b16[20..24], &1u32.to_le_bytes());
        assert_eq!(&b24[32..38], &[2, 0, 0, 0, b'/', 0]);
        // One layout does not decode as the other's where it matters: the 16-byte one read as
        // Humble's takes the sequence length from the namespace's bytes.
        let misread: Result<ParticipantEntitiesInfo24, _> = from_cdr(&b16);
        assert!(misread.map(|p| p.node_entities_info_seq.len() != 1).unwrap_or(true));
        assert_eq!(b24.len(), b16.len() + 8 * 2);
    }
}
