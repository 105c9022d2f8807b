//! Byte-exact CDR: every message type the bridge sends or receives, serialised by RustDDS (what
//! goes on the wire from the bridge), equals the bytes of the independent pure-Python `rosbags`
//! serialiser (PyPI `rosbags==0.11.9`, Humble and Jazzy type stores), and RustDDS reads the
//! `rosbags` bytes back into the same message.
//!
//! Needs `python3` with rosbags (`.ci/run` installs it); a missing package fails the test.

use std::path::PathBuf;
use std::process::Command;

use e2enav_ros2::msg::*;
use rustdds::no_key::SerializerAdapter;
use rustdds::{CDRSerializerAdapter, RepresentationIdentifier};
use serde::de::DeserializeOwned;
use serde::Serialize;

fn header(sec: i32, frame: &str) -> Header {
    Header { stamp: Time { sec, nanosec: 123_456_789 }, frame_id: frame.into() }
}

/// RustDDS's bytes with the 4-byte encapsulation header the writer puts in front.
fn rustdds_bytes<T: Serialize>(m: &T) -> Vec<u8> {
    let body = <CDRSerializerAdapter<T> as SerializerAdapter<T>>::to_bytes(m).unwrap();
    let mut out = <CDRSerializerAdapter<T> as SerializerAdapter<T>>::output_encoding().to_bytes().to_vec();
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(&body);
    out
}

fn rustdds_read<T: DeserializeOwned>(bytes: &[u8]) -> T {
    assert_eq!(&bytes[..2], &RepresentationIdentifier::CDR_LE.to_bytes());
    rustdds::serialization::deserialize_from_cdr_with_rep_id::<T>(&bytes[4..], RepresentationIdentifier::CDR_LE).unwrap().0
}

/// Reads bytes back and compares with the message they came from.
type Check = Box<dyn Fn(&[u8]) -> bool>;

struct Case {
    ros_type: &'static str,
    value: serde_json::Value,
    bytes: Vec<u8>,
    check: Check,
}

fn case<T: RosType + Serialize + DeserializeOwned + PartialEq + 'static>(m: T) -> Case {
    let ros_type = Box::leak(format!("{}/msg/{}", T::PACKAGE, T::NAME).into_boxed_str());
    let bytes = rustdds_bytes(&m);
    let value = serde_json::to_value(&m).unwrap();
    Case { ros_type, value, bytes, check: Box::new(move |b| rustdds_read::<T>(b) == m) }
}

fn cases() -> Vec<Case> {
    // Odd lengths and odd strings, so every alignment rule (4 after a string, 8 for f64 after
    // a 4-byte field, sequences of structs) is exercised.
    let ranges: Vec<f32> = (0..721).map(|i| 0.12 + i as f32 * 0.0123).collect();
    let scan = LaserScan {
        header: header(1_700_000_000, "base_scan"),
        angle_min: -std::f32::consts::PI,
        angle_max: std::f32::consts::PI,
        angle_increment: std::f32::consts::TAU / 720.0,
        time_increment: 0.000_277,
        scan_time: 0.2,
        range_min: 0.15,
        range_max: 12.0,
        ranges,
        intensities: vec![47.0, 0.0, 1.5],
    };
    let mut cov = [0.0; 36];
    for (i, c) in cov.iter_mut().enumerate() {
        *c = i as f64 * 0.001 - 0.01;
    }
    let odom = Odometry {
        header: header(12, "odom"),
        child_frame_id: "base_footprint".into(),
        pose: PoseWithCovariance { pose: Pose { position: Vector3 { x: 1.25, y: -0.5, z: 0.0 }, orientation: Quaternion::from_yaw(0.3) }, covariance: cov },
        twist: TwistWithCovariance { twist: Twist { linear: Vector3 { x: 0.2, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: -1.1 } }, covariance: cov.map(|c| -c) },
    };
    let goal = PoseStamped { header: header(99, "map"), pose: Pose { position: Vector3 { x: 2.0, y: 1.5, z: 0.0 }, orientation: Quaternion::from_yaw(-2.0) } };
    let twist = Twist { linear: Vector3 { x: 0.22, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: 2.84 } };
    let stamped = TwistStamped { header: header(5, "base_link"), twist };
    let tf = TfMessage {
        transforms: vec![
            TransformStamped { header: header(3, "map"), child_frame_id: "odom".into(), transform: Transform { translation: Vector3 { x: 0.5, y: 0.25, z: 0.0 }, rotation: Quaternion::from_yaw(0.1) } },
            TransformStamped { header: header(3, "odom"), child_frame_id: "base_footprint".into(), transform: Transform::default() },
        ],
    };
    let diag = DiagnosticArray {
        header: header(7, ""),
        status: vec![
            DiagnosticStatus {
                level: DiagnosticStatus::WARN,
                name: "e2enav_ros2: e2enav_bridge".into(),
                message: "command stale".into(),
                hardware_id: "robot0".into(),
                values: vec![KeyValue { key: "scans_in".into(), value: "1234".into() }, KeyValue { key: "scan_to_cmd_last_ms".into(), value: "2.5".into() }],
            },
            DiagnosticStatus { level: DiagnosticStatus::OK, name: "x".into(), message: String::new(), hardware_id: "ab".into(), values: vec![] },
        ],
    };
    vec![case(scan), case(odom), case(goal), case(twist), case(stamped), case(tf), case(diag)]
}

#[test]
fn rustdds_bytes_equal_rosbags_bytes_for_every_message_type() {
    let cases = cases();
    let dir = std::env::temp_dir().join(format!("e2enav_ros2_cdr_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("cases.json");
    let json: Vec<serde_json::Value> = cases.iter().map(|c| serde_json::json!({"type": c.ros_type, "value": c.value})).collect();
    std::fs::write(&input, serde_json::to_string(&json).unwrap()).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/cdr_reference.py");
    let out = Command::new("python3").arg(&script).arg(&input).output().expect("python3 runs");
    assert!(
        out.status.success(),
        "the rosbags reference failed (install it with `python3 -m pip install rosbags==0.11.9`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for distro in ["humble", "jazzy"] {
        let hexes = reference[distro].as_array().unwrap();
        assert_eq!(hexes.len(), cases.len());
        for (c, hex) in cases.iter().zip(hexes) {
            let hex = hex.as_str().unwrap();
            let theirs: Vec<u8> = (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
            if let Some(i) = c.bytes.iter().zip(&theirs).position(|(a, b)| a != b) {
                panic!("{distro} {}: first difference at byte {i} of {} (rustdds) / {} (rosbags)", c.ros_type, c.bytes.len(), theirs.len());
            }
            assert_eq!(c.bytes.len(), theirs.len(), "{distro} {}: lengths differ", c.ros_type);
            assert!((c.check)(&theirs), "{distro} {}: RustDDS reads the rosbags bytes back into the same message", c.ros_type);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
