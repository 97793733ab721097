//! Two runtimes in one process talking over real iceoryx2 shared memory, each test under its
//! own prefix, checked for leftovers in /dev/shm afterwards.

use std::time::Duration;

use sarex_ipc_types::{Detection, Detections, RobotPose};
use sarex_stage_runtime::{
    Flow, Input, Output, Runtime, StageConfig, Stamp, monotonic_ns, remove_prefixed_entries,
};

fn prefix(test: &str) -> String {
    format!("sxt{}{}_", std::process::id(), test)
}

/// After every node of the test is gone only the prefix's global management segment may be
/// left (iceoryx2 keeps it past the last node); remove it and return anything else.
fn leftovers(prefix: &str) -> Vec<String> {
    remove_prefixed_entries(prefix)
        .into_iter()
        .map(|p| p.display().to_string())
        .filter(|p| !p.ends_with(".global_mgmt"))
        .collect()
}

/// Removes the prefix's resources even when the test panics.
struct Cleanup(String);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_prefixed_entries(&self.0);
    }
}

fn detection(class_id: u16, x: f32) -> Detection {
    Detection {
        class_id,
        confidence: 0.8,
        position_m: [x, 1.0, 0.5],
        ..Detection::default()
    }
}

#[test]
fn samples_carry_the_trace_and_malformed_ones_are_counted_and_dropped() {
    let prefix = prefix("a");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut source = Runtime::new(StageConfig::new("src", 0, &prefix, dir.path().into())).unwrap();
        let mut out = Output::<Detections>::create(&mut source, "detections").unwrap();
        let config =
            StageConfig::new("sink", 1, &prefix, dir.path().into()).with_input("in", "src.detections", 8);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<Detections>::open(&mut sink, "in").unwrap();

        let origin = monotonic_ns();
        let stamp = Stamp::origin(7, origin);
        out.publish(&mut source, &stamp, |d| d.set(&[detection(3, 1.0)]))
            .unwrap();
        out.publish(&mut source, &stamp, |d| d.set(&[detection(3, f32::NAN)]))
            .unwrap();
        out.publish(&mut source, &stamp, |d| {
            d.set(&[detection(4, 2.0), detection(5, 3.0)])
        })
        .unwrap();

        let first = input.receive(&mut sink).unwrap().expect("first sample");
        assert_eq!(first.payload().as_slice(), &[detection(3, 1.0)]);
        assert_eq!(first.header().frame, 7);
        assert_eq!(first.header().origin_ns, origin);
        assert_eq!(first.header().trace().len(), 1);
        let hop = first.header().trace()[0];
        assert_eq!(hop.stage, 0);
        assert!(hop.publish_ns >= origin);
        drop(first);
        // The NaN sample is dropped and counted; the stage goes on with the next.
        let third = input.receive(&mut sink).unwrap().expect("third sample");
        assert_eq!(third.payload().as_slice().len(), 2);
        assert_eq!(third.header().sequence, 2);
        assert_eq!(sink.counters.malformed, 1);
        assert_eq!(sink.counters.received, 2);
        assert_eq!(
            sink.counters.dropped, 0,
            "a malformed sample is not a sequence gap"
        );
        assert_eq!(source.counters.published, 3);
        assert!(input.receive(&mut sink).unwrap().is_none());
    }
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// A source stage `src` on a thread of its own (iceoryx2's ipc ports are not Send) that
/// publishes `n` detections on `src.detections`, frames 0 to n − 1, 20 ms apart; joined, it
/// gives the count it published.
fn publish_apart(prefix: &str, run_dir: &std::path::Path, n: u64) -> std::thread::JoinHandle<u64> {
    let (p, run_dir) = (prefix.to_owned(), run_dir.to_path_buf());
    std::thread::spawn(move || {
        let mut source = Runtime::new(StageConfig::new("src", 0, &p, run_dir)).unwrap();
        let mut out = Output::<Detections>::create(&mut source, "detections").unwrap();
        for k in 0..n {
            std::thread::sleep(Duration::from_millis(20));
            out.publish(&mut source, &Stamp::origin(k, monotonic_ns()), |d| {
                d.set(&[detection(1, k as f32)])
            })
            .unwrap();
        }
        source.counters.published
    })
}

#[test]
fn the_loop_wakes_on_events_and_writes_a_summary() {
    let prefix = prefix("b");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let config =
            StageConfig::new("sink", 1, &prefix, dir.path().into()).with_input("in", "src.detections", 2);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<Detections>::open(&mut sink, "in").unwrap();
        let publisher = publish_apart(&prefix, dir.path(), 5);
        let mut seen = Vec::new();
        sink.run(Duration::from_secs(5), |rt| {
            while let Some(s) = input.receive(rt)? {
                seen.push(s.header().frame);
            }
            Ok(if seen.len() == 5 {
                Flow::Stop
            } else {
                Flow::Continue
            })
        })
        .unwrap();
        assert_eq!(seen, vec![0, 1, 2, 3, 4]);
        assert_eq!(publisher.join().unwrap(), 5);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("sink.summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["counters"]["received"], 5);
    }
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// A step with work in hand (`Flow::Again`) is called again without waiting for an event or
/// a tick, and takes what arrives meanwhile.
#[test]
fn a_step_with_work_in_hand_is_called_again_without_waiting() {
    let prefix = prefix("g");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let config =
            StageConfig::new("sink", 1, &prefix, dir.path().into()).with_input("in", "src.detections", 8);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<Detections>::open(&mut sink, "in").unwrap();
        let publisher = publish_apart(&prefix, dir.path(), 3);
        let (mut calls, mut seen) = (0u64, Vec::new());
        let tick = Duration::from_millis(500);
        let begun = std::time::Instant::now();
        sink.run(tick, |rt| {
            calls += 1;
            while let Some(s) = input.receive(rt)? {
                seen.push(s.header().frame);
            }
            Ok(if seen.len() == 3 { Flow::Stop } else { Flow::Again })
        })
        .unwrap();
        publisher.join().unwrap();
        assert_eq!(seen, vec![0, 1, 2]);
        // A loop that waited would have called the step once at the start, once per event
        // (three) and once per tick: a few times, not the step's pace.
        let ticks = (begun.elapsed().as_secs_f64() / tick.as_secs_f64()).ceil() as u64;
        assert!(calls > 2 * (1 + 3 + ticks), "{calls} calls in {ticks} ticks");
    }
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// A stamp made right after its sample's receive starts at the receive time (no second clock
/// read); after anything timed in between — a clock read, another receive, the loop's next
/// step — the clock is read again. The start goes into the derived sample's trace.
#[test]
fn a_stamp_starts_at_the_receive_unless_something_was_timed_since() {
    let prefix = prefix("s");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut source = Runtime::new(StageConfig::new("src", 0, &prefix, dir.path().into())).unwrap();
        let mut out = Output::<Detections>::create(&mut source, "detections").unwrap();
        let config =
            StageConfig::new("mid", 1, &prefix, dir.path().into()).with_input("in", "src.detections", 8);
        let mut mid = Runtime::new(config).unwrap();
        let mut input = Input::<Detections>::open(&mut mid, "in").unwrap();
        let mut derived = Output::<Detections>::create(&mut mid, "detections").unwrap();
        let config =
            StageConfig::new("sink", 2, &prefix, dir.path().into()).with_input("in", "mid.detections", 8);
        let mut sink = Runtime::new(config).unwrap();
        let mut last = Input::<Detections>::open(&mut sink, "in").unwrap();
        let mut send = |k: u64| {
            out.publish(&mut source, &Stamp::origin(k, monotonic_ns()), |d| {
                d.set(&[detection(1, 1.0)])
            })
            .unwrap()
        };
        let pause = || std::thread::sleep(Duration::from_millis(2));
        let pause_ns = 2_000_000;

        // At once: the receive time.
        send(0);
        let a = input.receive(&mut mid).unwrap().unwrap();
        let stamp = a.stamp();
        assert_eq!(stamp.start_ns, a.receive_ns);
        derived.publish(&mut mid, &stamp, |d| d.set(&[])).unwrap();
        let hop = *last
            .receive(&mut sink)
            .unwrap()
            .unwrap()
            .header()
            .trace()
            .last()
            .unwrap();
        assert_eq!((hop.receive_ns, hop.start_ns), (a.receive_ns, a.receive_ns));
        drop(a); // (a stage holds a few samples at a time)

        // After a clock read.
        send(1);
        let b = input.receive(&mut mid).unwrap().unwrap();
        let _ = monotonic_ns();
        pause();
        assert!(b.stamp().start_ns >= b.receive_ns + pause_ns);
        drop(b);

        // After another receive.
        send(2);
        send(3);
        let c = input.receive(&mut mid).unwrap().unwrap();
        let d = input.receive(&mut mid).unwrap().unwrap();
        pause();
        assert!(c.stamp().start_ns >= c.receive_ns + pause_ns);
        drop((c, d));

        // In the loop's next step (the step in between receives nothing and reads no clock).
        send(4);
        let mut kept = None;
        let mut started = Vec::new();
        mid.run(Duration::from_millis(5), |rt| {
            match kept.as_ref() {
                None => kept = input.receive(rt)?,
                Some(e) => started.push((e.receive_ns, e.stamp().start_ns)),
            }
            Ok(if started.is_empty() {
                Flow::Continue
            } else {
                Flow::Stop
            })
        })
        .unwrap();
        let (receive_ns, start_ns) = started[0];
        assert!(start_ns > receive_ns, "{start_ns} after {receive_ns}");
    }
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

#[test]
fn a_nan_pose_is_malformed_and_the_next_pose_is_taken() {
    let prefix = prefix("c");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut source = Runtime::new(StageConfig::new("sensor", 0, &prefix, dir.path().into())).unwrap();
        let mut out = Output::<RobotPose>::create(&mut source, "pose").unwrap();
        let config =
            StageConfig::new("policy", 4, &prefix, dir.path().into()).with_input("pose", "sensor.pose", 8);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<RobotPose>::open(&mut sink, "pose").unwrap();
        for (frame, x_m) in [(0, f64::NAN), (1, 2.0)] {
            out.publish(&mut source, &Stamp::origin(frame, monotonic_ns()), |p| {
                *p = RobotPose {
                    x_m,
                    y_m: 1.0,
                    ..RobotPose::default()
                };
                Ok(())
            })
            .unwrap();
        }
        let pose = input.receive(&mut sink).unwrap().expect("the valid pose");
        assert_eq!((pose.header().frame, pose.payload().x_m), (1, 2.0));
        assert_eq!((sink.counters.malformed, sink.counters.received), (1, 1));
    }
    assert!(leftovers(&prefix).is_empty());
}

/// Listeners on the event service paired with `service`.
fn listeners(rt: &Runtime, service: &str) -> usize {
    use iceoryx2::prelude::*;
    use iceoryx2::service::port_factory::PortFactory;
    let name = ServiceName::new(&format!("{service}.event")).unwrap();
    // A busy-polling input does not even create the event service.
    rt.node()
        .service_builder(&name)
        .event()
        .open()
        .map_or(0, |event| event.dynamic_config().number_of_listeners())
}

/// Guards the busy-poll path of `sarex bench hop`: a busy-polling input must not open a
/// listener (each notify to it would be a syscall, and the loop would drain it every spin),
/// must still receive every sample in `Runtime::run`, and must not take the wake-ups of an
/// event-driven subscriber of the same topic.
#[test]
fn a_busy_polling_input_opens_no_listener_and_still_receives_everything() {
    let prefix = prefix("d");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut config =
            StageConfig::new("busy", 1, &prefix, dir.path().into()).with_input("in", "src.detections", 8);
        config.busy_poll = true;
        let mut busy = Runtime::new(config).unwrap();
        let mut input = Input::<Detections>::open(&mut busy, "in").unwrap();
        assert_eq!(listeners(&busy, "src.detections"), 0);
        let waiting =
            StageConfig::new("waiting", 2, &prefix, dir.path().into()).with_input("in", "src.detections", 8);
        let mut waiting = Runtime::new(waiting).unwrap();
        let _event_input = Input::<Detections>::open(&mut waiting, "in").unwrap();
        assert_eq!(listeners(&busy, "src.detections"), 1);

        let (p, run_dir) = (prefix.clone(), dir.path().to_path_buf());
        let publisher = std::thread::spawn(move || {
            let mut source = Runtime::new(StageConfig::new("src", 0, &p, run_dir)).unwrap();
            let mut out = Output::<Detections>::create(&mut source, "detections").unwrap();
            std::thread::sleep(Duration::from_millis(50));
            for k in 0..5 {
                out.publish(&mut source, &Stamp::origin(k, monotonic_ns()), |d| {
                    d.set(&[detection(1, k as f32)])
                })
                .unwrap();
                std::thread::sleep(Duration::from_millis(5));
            }
        });
        let mut seen = Vec::new();
        let started = std::time::Instant::now();
        busy.run(Duration::from_millis(100), |rt| {
            while let Some(s) = input.receive(rt)? {
                seen.push(s.header().frame);
            }
            // A bound on the wait, not a timing assertion: the test fails below if it hits.
            Ok(
                if seen.len() == 5 || started.elapsed() > Duration::from_secs(20) {
                    Flow::Stop
                } else {
                    Flow::Continue
                },
            )
        })
        .unwrap();
        publisher.join().unwrap();
        assert_eq!(seen, vec![0, 1, 2, 3, 4]);
    }
    assert!(leftovers(&prefix).is_empty());
}

/// A recycled loan skips zeroing the payload (so a 7.6 MB basis is not written twice per
/// frame) but resets the small fields: after full maps have gone through every chunk of the
/// publisher's pool, a recycled loan still holds their cells, its sizes and origin are the
/// defaults, and a smaller map written into it arrives valid and as written.
#[test]
fn a_recycled_loan_keeps_the_bulk_cells_and_resets_the_small_fields() {
    use sarex_ipc_types::{CELL_FREE, CELL_OCCUPIED, MAX_MAP_CELLS, MAX_MAP_SIDE, OccupancyMap};
    let prefix = prefix("r");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut source = Runtime::new(StageConfig::new("src", 0, &prefix, dir.path().into())).unwrap();
        let mut out = Output::<OccupancyMap>::create(&mut source, "map").unwrap();
        let config = StageConfig::new("sink", 1, &prefix, dir.path().into()).with_input("in", "src.map", 2);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<OccupancyMap>::open(&mut sink, "in").unwrap();
        let stamp = Stamp::origin(0, monotonic_ns());
        // More samples than the pool has chunks (its size follows the service's queue limits:
        // well under 1,000), each received and released before the next.
        for _ in 0..1000 {
            out.publish(&mut source, &stamp, |m| {
                m.width = MAX_MAP_SIDE as u32;
                m.height = MAX_MAP_SIDE as u32;
                m.resolution_m = 0.1;
                m.origin_x_m = 3.0;
                m.cells.fill(CELL_OCCUPIED);
                Ok(())
            })
            .unwrap();
            assert!(input.receive(&mut sink).unwrap().is_some());
        }
        let mut loaned = out.loan_recycled().unwrap();
        let map = loaned.payload_mut();
        assert_eq!(
            (map.width, map.height, map.resolution_m, map.origin_x_m),
            (0, 0, 0.0, 0.0)
        );
        assert_eq!(map.cells[MAX_MAP_CELLS - 1], CELL_OCCUPIED, "the loan was zeroed");
        map.width = 10;
        map.height = 10;
        map.resolution_m = 0.5;
        map.cells[..100].fill(CELL_FREE);
        out.send(&mut source, &stamp, loaned).unwrap();
        let got = input.receive(&mut sink).unwrap().expect("the recycled sample");
        assert_eq!((got.payload().width, got.payload().height), (10, 10));
        assert!(got.payload().cells[..100].iter().all(|&c| c == CELL_FREE));
        assert_eq!(sink.counters.malformed, 0);
    }
    assert_eq!(leftovers(&prefix), Vec::<String>::new());
}

#[test]
fn a_tool_queues_every_small_sample_a_stage_keeps_its_last_eight() {
    // (the queue depth is the bytes budget over the chunk, within 32..=4096)
    let chunk = |payload: usize| payload + std::mem::size_of::<sarex_ipc_types::SampleHeader>();
    assert_eq!(sarex_stage_runtime::max_buffer::<RobotPose>(), 4096);
    assert_eq!(
        sarex_stage_runtime::max_buffer::<Detections>(),
        (2 * 1024 * 1024 / chunk(std::mem::size_of::<Detections>())).min(4096)
    );
    assert_eq!(sarex_stage_runtime::max_buffer::<[u8; 200_000]>(), 32);
    assert_eq!(
        sarex_stage_runtime::max_buffer::<[u8; 8192]>(),
        2 * 1024 * 1024 / chunk(8192)
    );

    let prefix = prefix("q");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let config =
            StageConfig::new("sink", 1, &prefix, dir.path().into()).with_input("in", "src.pose", 100);
        let mut sink = Runtime::new(config).unwrap();
        let mut input = Input::<RobotPose>::open(&mut sink, "in").unwrap();
        let tool_node = sarex_stage_runtime::run_node(&prefix, "tool").unwrap();
        let (tool, _listener) =
            sarex_stage_runtime::subscribe::<RobotPose>(&tool_node, "src.pose", usize::MAX).unwrap();
        let mut source = Runtime::new(StageConfig::new("src", 0, &prefix, dir.path().into())).unwrap();
        let mut out = Output::<RobotPose>::create(&mut source, "pose").unwrap();
        for frame in 0..200 {
            out.publish(&mut source, &Stamp::origin(frame, monotonic_ns()), |_| Ok(()))
                .unwrap();
        }
        let mut frames = Vec::new();
        while let Some(sample) = tool.receive().unwrap() {
            frames.push(sample.user_header().frame);
        }
        assert_eq!(frames, (0..200).collect::<Vec<u64>>(), "the tool lost samples");
        let mut kept = Vec::new();
        while let Some(sample) = input.receive(&mut sink).unwrap() {
            kept.push(sample.header().frame);
        }
        assert_eq!(
            kept,
            (192..200).collect::<Vec<u64>>(),
            "a stage input holds at most 8"
        );
    }
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// What a stage remembers is what a restart recalls, also when a shorter state follows a
/// longer one (the file is written in place and padded) and when the restarted process
/// writes into the file an earlier one left.
#[test]
fn a_restart_recalls_the_last_state_remembered_whatever_its_length() {
    let prefix = prefix("r");
    let _cleanup = Cleanup(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    {
        let mut first = Runtime::new(StageConfig::new("sensor", 0, &prefix, dir.path().into())).unwrap();
        assert_eq!(first.recall::<Vec<u32>>(), None, "nothing remembered yet");
        first.remember(&vec![123_456u32; 40]).unwrap();
        first.remember(&vec![7u32; 3]).unwrap();
        assert_eq!(first.recall::<Vec<u32>>(), Some(vec![7; 3]));
    }
    let mut again = Runtime::new(StageConfig::new("sensor", 0, &prefix, dir.path().into())).unwrap();
    assert_eq!(
        again.recall::<Vec<u32>>(),
        Some(vec![7; 3]),
        "a restart recalls it"
    );
    again.remember(&vec![1u32]).unwrap();
    assert_eq!(again.recall::<Vec<u32>>(), Some(vec![1]));
    let text = std::fs::read_to_string(sarex_stage_runtime::resume_path(dir.path(), "sensor")).unwrap();
    assert_eq!(text.trim_end(), "[1]", "the JSON, then only padding");
    drop(again);
    let left = leftovers(&prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}
