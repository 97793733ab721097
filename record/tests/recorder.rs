//! The recorder on real iceoryx2 topics under a test prefix: what it counts as lost.

use sarex_ipc_types::RobotPose;
use sarex_record::codec::Recordable;
use sarex_record::recorder::{RecordOptions, Recorder};
use sarex_record::write::{Compression, Provenance, Topic};
use sarex_stage_runtime::{Output, Runtime, StageConfig, Stamp, monotonic_ns, remove_prefixed_entries};

/// Removes the prefix's resources even when the test panics.
struct Cleanup(String);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_prefixed_entries(&self.0);
    }
}

/// Publishes poses 0 and 1, then starts a recorder (which gets pose 1 only, as history),
/// publishes pose 2, and returns the recorder's lost count for the topic.
fn lost_when_joining_after_two_samples(from_start: bool) -> u64 {
    let prefix = format!("sxr{}{}_", std::process::id(), u8::from(from_start));
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let mut rt = Runtime::new(StageConfig::new("src", 0, &prefix, dir.path().into())).unwrap();
    let mut out = Output::<RobotPose>::create(&mut rt, "pose").unwrap();
    let mut send = |rt: &mut Runtime, frame| {
        out.publish(rt, &Stamp::origin(frame, monotonic_ns()), |_| Ok(()))
            .unwrap()
    };
    send(&mut rt, 0);
    send(&mut rt, 1);
    let recorder = Recorder::start(RecordOptions {
        prefix: prefix.clone(),
        topics: vec![Topic {
            name: "src.pose".into(),
            type_name: RobotPose::TYPE_NAME.into(),
        }],
        path: dir.path().join("poses.mcap"),
        compression: Compression::None,
        provenance: Provenance::default(),
        foxglove: false,
        from_start,
    })
    .unwrap();
    send(&mut rt, 2);
    let report = recorder.stop().unwrap();
    assert_eq!(report.messages(), 2, "pose 1 (history) and pose 2");
    report.lost()
}

#[test]
fn a_recorder_started_before_the_stages_counts_a_missing_first_sample_as_lost() {
    assert_eq!(lost_when_joining_after_two_samples(true), 1);
    assert_eq!(
        lost_when_joining_after_two_samples(false),
        0,
        "attached mid-run, the first sample seen is where the topic starts"
    );
}
