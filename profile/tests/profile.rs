//! Tests of the profiler against independent computations on synthetic traces.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_ipc_types::{MAX_TRACE_HOPS, SampleHeader, TraceHop};
use sarex_profile::{Profiler, ProfilerConfig, Report, Stats};

const MS: u64 = 1_000_000;

/// A header with `hops` given as `(stage, receive_ns, start_ns, publish_ns)`.
fn header(sequence: u64, frame: u64, origin_ns: u64, hops: &[(u32, u64, u64, u64)]) -> SampleHeader {
    let mut header = SampleHeader {
        sequence,
        frame,
        origin_ns,
        ..SampleHeader::default()
    };
    for &(stage, receive_ns, start_ns, publish_ns) in hops {
        header.push_hop(TraceHop {
            stage,
            _reserved: 0,
            receive_ns,
            start_ns,
            publish_ns,
        });
    }
    header
}

/// Where a synthetic delay is added.
#[derive(Clone, Copy)]
enum Delay {
    None,
    Processing(usize, u64),
    Queueing(usize, u64),
}

/// A linear pipeline of `stages` stages run for `frames` frames with random times, and the
/// raw values each row should see (collected as generated, not recomputed from headers).
struct Synthetic {
    /// Per frame, the sample each stage published: (topic, header).
    samples: Vec<Vec<(String, SampleHeader)>>,
    queueing: Vec<Vec<u64>>,
    processing: Vec<Vec<u64>>,
    /// transport[i]: edge i − 1 → i (transport[0] unused).
    transport: Vec<Vec<u64>>,
    end_to_end: Vec<u64>,
}

fn topic(stage: usize) -> String {
    format!("s{stage}.out")
}

/// Log-uniform in 1 µs .. 20 ms, or 0 one time in five when `zeros`.
fn draw(rng: &mut ChaCha8Rng, zeros: bool) -> u64 {
    if zeros && rng.random_range(0..5) == 0 {
        return 0;
    }
    let log = rng.random_range((1e3f64).ln()..(2e7f64).ln());
    log.exp() as u64
}

fn synthetic(seed: u64, stages: usize, frames: u64, delay: Delay) -> Synthetic {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Synthetic {
        samples: Vec::new(),
        queueing: vec![Vec::new(); stages],
        processing: vec![Vec::new(); stages],
        transport: vec![Vec::new(); stages],
        end_to_end: Vec::new(),
    };
    for frame in 0..frames {
        let origin = 1_000_000_000 + frame * 33_333_333;
        let mut hops: Vec<(u32, u64, u64, u64)> = Vec::new();
        let mut published = Vec::new();
        for stage in 0..stages {
            // Draw the same numbers whatever the delay, so runs differ only by it.
            let transport = draw(&mut rng, false);
            let mut queueing = draw(&mut rng, true);
            let mut processing = draw(&mut rng, false);
            match delay {
                Delay::Processing(s, d) if s == stage => processing += d,
                Delay::Queueing(s, d) if s == stage && stage > 0 => queueing += d,
                _ => {}
            }
            let receive = match hops.last() {
                None => origin,
                Some(&(_, _, _, publish)) => publish + transport,
            };
            let (queueing, transport) = if stage == 0 { (0, 0) } else { (queueing, transport) };
            let start = receive + queueing;
            let publish = start + processing;
            hops.push((stage as u32, receive, start, publish));
            out.queueing[stage].push(queueing);
            out.processing[stage].push(processing);
            if stage > 0 {
                out.transport[stage].push(transport);
            }
            published.push((topic(stage), header(frame, frame, origin, &hops)));
        }
        out.end_to_end.push(hops.last().unwrap().3 - origin);
        out.samples.push(published);
    }
    out
}

fn config(stages: usize) -> ProfilerConfig {
    ProfilerConfig {
        stage_names: (0..stages).map(|i| format!("s{i}")).collect(),
        end_to_end_topics: vec![topic(stages - 1)],
        ..ProfilerConfig::default()
    }
}

/// Feeds every topic's samples, frame by frame, in publish order.
fn feed_all(profiler: &mut Profiler, synthetic: &Synthetic) {
    for frame in &synthetic.samples {
        for (topic, header) in frame {
            profiler.observe(topic, header);
        }
    }
}

/// Feeds only the last stage's samples.
fn feed_last(profiler: &mut Profiler, synthetic: &Synthetic) {
    for frame in &synthetic.samples {
        let (topic, header) = frame.last().unwrap();
        profiler.observe(topic, header);
    }
}

fn report_of(synthetic: &Synthetic, stages: usize) -> Report {
    let mut profiler = Profiler::new(config(stages));
    feed_all(&mut profiler, synthetic);
    profiler.report()
}

mod percentiles {
    use super::*;

    /// The row's statistics against sorting the raw values: nearest-rank percentiles within
    /// the histograms' 3 significant digits, exact count, min, max and mean.
    fn check(what: &str, stats: &Stats, mut values: Vec<u64>) {
        values.sort_unstable();
        let n = values.len();
        assert_eq!(stats.count, n as u64, "{what}: count");
        for (q, got) in [
            (0.5, stats.p50_ns),
            (0.9, stats.p90_ns),
            (0.99, stats.p99_ns),
            (0.999, stats.p999_ns),
        ] {
            let rank = ((q * n as f64).ceil() as usize).max(1);
            let exact = values[rank - 1];
            let error = (got as f64 - exact as f64).abs();
            assert!(
                error <= exact as f64 * 1e-3,
                "{what}: p{} = {got}, sorted values give {exact}",
                q * 100.0
            );
        }
        assert_eq!(stats.max_ns, values[n - 1], "{what}: max");
        assert_eq!(stats.min_ns, values[0], "{what}: min");
        let sum: u128 = values.iter().map(|&v| u128::from(v)).sum();
        let mean = (sum as f64 / n as f64).round() as u64;
        assert!(
            stats.mean_ns.abs_diff(mean) <= 1,
            "{what}: mean {} vs {mean}",
            stats.mean_ns
        );
    }

    #[test]
    fn every_row_agrees_with_sorting_the_raw_values() {
        for (seed, frames) in [(1, 20_000), (2, 1_000), (3, 7)] {
            let stages = 4;
            let synthetic = synthetic(seed, stages, frames, Delay::None);
            let report = report_of(&synthetic, stages);
            assert_eq!(report.stages.len(), stages);
            assert_eq!(report.hops.len(), stages - 1);
            for (i, row) in report.stages.iter().enumerate() {
                assert_eq!(row.stage, i as u32);
                check(
                    &format!("stage {i} queueing"),
                    &row.queueing,
                    synthetic.queueing[i].clone(),
                );
                check(
                    &format!("stage {i} processing"),
                    &row.processing,
                    synthetic.processing[i].clone(),
                );
            }
            for row in &report.hops {
                assert_eq!(row.to, row.from + 1);
                check(
                    &format!("hop {} → {}", row.from, row.to),
                    &row.transport,
                    synthetic.transport[row.to as usize].clone(),
                );
            }
            assert_eq!(report.end_to_end.len(), 1);
            check(
                "end to end",
                &report.end_to_end[0].latency,
                synthetic.end_to_end.clone(),
            );
        }
    }

    #[test]
    fn a_single_value_is_every_percentile() {
        let mut profiler = Profiler::new(ProfilerConfig::default());
        profiler.observe("a.out", &header(0, 0, 100, &[(0, 100, 100, 123_456_789)]));
        let stats = profiler.report().stages[0].processing;
        assert_eq!(
            stats,
            Stats {
                count: 1,
                p50_ns: 123_456_689,
                p90_ns: 123_456_689,
                p99_ns: 123_456_689,
                p999_ns: 123_456_689,
                min_ns: 123_456_689,
                max_ns: 123_456_689,
                mean_ns: 123_456_689,
            }
        );
    }
}

mod dedup {
    use super::*;

    #[test]
    fn all_topics_and_the_end_to_end_topic_alone_give_the_same_rows() {
        let stages = 5;
        let synthetic = synthetic(7, stages, 3_000, Delay::None);
        let all = report_of(&synthetic, stages);
        let mut profiler = Profiler::new(config(stages));
        feed_last(&mut profiler, &synthetic);
        let last = profiler.report();
        assert_eq!(all.stages, last.stages);
        assert_eq!(all.hops, last.hops);
        assert_eq!(all.end_to_end, last.end_to_end);
        // Each hop once: not once per downstream sample that carries it.
        for row in &all.stages {
            assert_eq!(row.processing.count, 3_000, "{}", row.name);
        }
        for row in &all.hops {
            assert_eq!(row.transport.count, 3_000);
        }
    }

    #[test]
    fn an_unbounded_window_gives_the_same_rows_as_the_default() {
        let stages = 4;
        let synthetic = synthetic(8, stages, 500, Delay::None);
        let bounded = report_of(&synthetic, stages);
        let mut profiler = Profiler::new(ProfilerConfig {
            dedup_window_ns: None,
            ..config(stages)
        });
        feed_all(&mut profiler, &synthetic);
        let unbounded = profiler.report();
        assert_eq!(bounded, unbounded);
        assert_eq!(bounded.stale_hops, 0);
    }

    #[test]
    fn a_sample_fed_twice_counts_its_hops_once() {
        let mut profiler = Profiler::new(ProfilerConfig::default());
        let h = header(0, 0, 0, &[(0, 0, 0, 10), (1, 20, 25, 40)]);
        profiler.observe("b.out", &h);
        profiler.observe("b.out", &h);
        let report = profiler.report();
        assert_eq!(report.stages[0].processing.count, 1);
        assert_eq!(report.stages[1].processing.count, 1);
        assert_eq!(report.hops[0].transport.count, 1);
        // The end-to-end row counts samples, and this one was observed twice.
        assert_eq!(report.end_to_end[0].latency.count, 2);
    }

    #[test]
    fn two_publishes_of_one_stage_for_one_frame_are_two_hops() {
        // A source publishing depth and pose for the same frame: two real publishes.
        let mut profiler = Profiler::new(ProfilerConfig::default());
        profiler.observe("sensor.depth", &header(0, 0, 0, &[(0, 0, 0, 10)]));
        profiler.observe("sensor.pose", &header(0, 0, 0, &[(0, 0, 0, 12)]));
        assert_eq!(profiler.report().stages[0].processing.count, 2);
    }

    #[test]
    fn hops_older_than_the_window_are_stale_and_not_counted() {
        let mut profiler = Profiler::new(ProfilerConfig {
            dedup_window_ns: Some(1_000 * MS),
            ..ProfilerConfig::default()
        });
        let late = header(0, 1, 0, &[(0, 0, 0, 10 * MS)]);
        profiler.observe(
            "a.out",
            &header(0, 500, 10_000 * MS, &[(0, 10_000 * MS, 10_000 * MS, 10_001 * MS)]),
        );
        profiler.observe("a.out", &late);
        profiler.observe("a.out", &late);
        let report = profiler.report();
        assert_eq!(report.stale_hops, 2);
        assert_eq!(report.stages[0].processing.count, 1);
        assert!(report.to_string().contains("2 stale hops"));
    }
}

mod delay {
    use super::*;

    /// `moved` is `base` shifted by `d` in every statistic, to within the histograms'
    /// precision (the maximum and mean exactly).
    fn assert_shifted(what: &str, base: &Stats, moved: &Stats, d: u64) {
        assert_eq!(base.count, moved.count, "{what}");
        for (a, b) in [
            (base.p50_ns, moved.p50_ns),
            (base.p90_ns, moved.p90_ns),
            (base.p99_ns, moved.p99_ns),
            (base.p999_ns, moved.p999_ns),
        ] {
            let error = ((b as f64 - a as f64) - d as f64).abs();
            assert!(
                error <= 1e-3 * (a + b) as f64 + 1.0,
                "{what}: {a} → {b}, expected +{d}"
            );
        }
        assert_eq!(moved.max_ns, base.max_ns + d, "{what}: max");
        assert_eq!(moved.mean_ns, base.mean_ns + d, "{what}: mean");
    }

    fn check(delay: Delay, stage: usize, processing: bool) {
        let stages = 5;
        let d = 5 * MS;
        let base = report_of(&synthetic(11, stages, 2_000, Delay::None), stages);
        let moved = report_of(&synthetic(11, stages, 2_000, delay), stages);
        for (b, m) in base.stages.iter().zip(&moved.stages) {
            if b.stage as usize == stage {
                let (bs, ms, other_b, other_m) = if processing {
                    (&b.processing, &m.processing, &b.queueing, &m.queueing)
                } else {
                    (&b.queueing, &m.queueing, &b.processing, &m.processing)
                };
                assert_shifted(&b.name, bs, ms, d);
                assert_eq!(other_b, other_m, "{}: the other metric", b.name);
            } else {
                assert_eq!(b, m, "{} must not change", b.name);
            }
        }
        assert_eq!(base.hops, moved.hops, "transport must not change");
        assert_shifted(
            "end to end",
            &base.end_to_end[0].latency,
            &moved.end_to_end[0].latency,
            d,
        );
    }

    #[test]
    fn five_ms_more_processing_moves_that_stage_and_end_to_end_only() {
        check(Delay::Processing(2, 5 * MS), 2, true);
        check(Delay::Processing(0, 5 * MS), 0, true);
    }

    #[test]
    fn five_ms_more_queueing_moves_that_stage_and_end_to_end_only() {
        check(Delay::Queueing(3, 5 * MS), 3, false);
    }
}

mod accounting {
    use super::*;

    fn one_hop(sequence: u64) -> SampleHeader {
        let t = 1_000 + sequence * 100;
        header(sequence, sequence, t, &[(0, t, t, t + 10)])
    }

    #[test]
    fn sequence_gaps_and_added_drops_are_dropped() {
        let mut profiler = Profiler::new(ProfilerConfig::default());
        for sequence in [0, 1, 2, 5, 6, 9] {
            profiler.observe("a.out", &one_hop(sequence));
        }
        // A publisher restart: the sequence goes back, which is no drop.
        for sequence in [0, 1, 3] {
            profiler.observe("a.out", &one_hop(sequence));
        }
        // Another topic's first sample does not count the sequence numbers before it.
        profiler.observe("b.out", &one_hop(40));
        profiler.observe("b.out", &one_hop(41));
        profiler.add_dropped("b.out", 3);
        profiler.add_dropped("c.out", 2);
        let report = profiler.report();
        let dropped: Vec<(&str, u64)> = report
            .topics
            .iter()
            .map(|t| (t.topic.as_str(), t.dropped))
            .collect();
        assert_eq!(dropped, [("a.out", 2 + 2 + 1), ("b.out", 3), ("c.out", 2)]);
        assert_eq!(report.dropped, 10);
        assert_eq!(report.topics[0].samples, 9);
        assert!(
            report
                .to_string()
                .contains("dropped: 10 (a.out 5, b.out 3, c.out 2)")
        );
    }

    #[test]
    fn samples_over_the_deadline_are_late() {
        let mut profiler = Profiler::new(ProfilerConfig {
            end_to_end_topics: vec!["p.action".into()],
            deadline_ns: Some(10 * MS),
            ..ProfilerConfig::default()
        });
        let latencies = [5 * MS, 10 * MS - 1, 10 * MS, 10 * MS + 1, 50 * MS];
        for (i, &latency) in latencies.iter().enumerate() {
            let origin = i as u64 * 100 * MS;
            let h = header(
                i as u64,
                i as u64,
                origin,
                &[
                    (0, origin, origin, origin + 1),
                    (1, origin + 2, origin + 3, origin + latency),
                ],
            );
            profiler.observe("p.action", &h);
            // The same latency on another topic is not end to end, so never late.
            profiler.observe(
                "q.other",
                &header(
                    i as u64,
                    i as u64,
                    origin,
                    &[(0, origin, origin, origin + latency)],
                ),
            );
        }
        let report = profiler.report();
        assert_eq!(report.late, 2);
        assert_eq!(report.end_to_end.len(), 1);
        assert_eq!(report.end_to_end[0].late, 2);
        assert!(
            report
                .to_string()
                .contains("late: 2 of 5 end-to-end samples over the 10.000 ms deadline")
        );

        let mut without = Profiler::new(ProfilerConfig {
            end_to_end_topics: vec!["p.action".into()],
            ..ProfilerConfig::default()
        });
        without.observe("p.action", &header(0, 0, 0, &[(0, 0, 0, 50 * MS)]));
        assert_eq!(without.report().late, 0);
    }

    #[test]
    fn without_configured_topics_the_longest_traces_are_end_to_end() {
        let mut profiler = Profiler::new(ProfilerConfig::default());
        profiler.observe("sensor.depth", &header(0, 0, 0, &[(0, 0, 0, 10)]));
        profiler.observe(
            "policy.action",
            &header(0, 0, 0, &[(0, 0, 0, 10), (1, 11, 12, 30)]),
        );
        profiler.observe("log.action", &header(0, 0, 0, &[(0, 0, 0, 10), (2, 11, 12, 40)]));
        let topics: Vec<String> = profiler
            .report()
            .end_to_end
            .into_iter()
            .map(|r| r.topic)
            .collect();
        assert_eq!(topics, ["log.action", "policy.action"]);
    }

    #[test]
    fn a_configured_topic_never_seen_has_an_empty_row() {
        let profiler = Profiler::new(ProfilerConfig {
            end_to_end_topics: vec!["policy.action".into()],
            ..ProfilerConfig::default()
        });
        let report = profiler.report();
        assert_eq!(report.end_to_end[0].latency, Stats::default());
        assert!(report.to_string().contains("policy.action"));
    }

    #[test]
    fn an_unknown_stage_index_is_named_stage_n() {
        let mut profiler = Profiler::new(ProfilerConfig {
            stage_names: vec!["sensor".into(), "adapter".into()],
            ..ProfilerConfig::default()
        });
        profiler.observe("x.out", &header(0, 0, 0, &[(0, 0, 0, 10), (7, 20, 30, 40)]));
        let report = profiler.report();
        let names: Vec<&str> = report.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["sensor", "stage 7"]);
        assert_eq!(
            (report.hops[0].from_name.as_str(), report.hops[0].to_name.as_str()),
            ("sensor", "stage 7")
        );
        assert!(report.to_string().contains("sensor → stage 7"));
    }

    #[test]
    fn malformed_headers_are_counted_and_skipped_without_panicking() {
        let mut profiler = Profiler::new(ProfilerConfig::default());
        let mut too_many = header(0, 0, 0, &[(0, 0, 0, 10)]);
        too_many.hops = MAX_TRACE_HOPS as u32 + 1;
        let mut absurd = too_many;
        absurd.hops = u32::MAX;
        let bad = [
            too_many,
            absurd,
            header(0, 0, 0, &[]),                              // no hop
            header(0, 0, 0, &[(0, 0, 20, 10)]),                // publish before start
            header(0, 0, 0, &[(0, 5, 3, 10)]),                 // start before receive
            header(0, 0, 100, &[(0, 50, 60, 200)]),            // received before the origin
            header(0, 0, 0, &[(0, 0, 0, 10), (1, 5, 20, 30)]), // received before upstream published
            header(0, 0, u64::MAX, &[(0, 0, 0, u64::MAX)]),    // received before the origin
        ];
        for (i, h) in bad.iter().enumerate() {
            let mut h = *h;
            h.sequence = i as u64;
            profiler.observe("bad.out", &h);
        }
        let report = profiler.report();
        assert_eq!(report.malformed, bad.len() as u64);
        assert!(report.stages.is_empty() && report.hops.is_empty());
        assert_eq!(
            report.dropped, 0,
            "malformed samples still count for the sequence"
        );
        // A good sample afterwards is recorded as usual.
        profiler.observe("bad.out", &header(bad.len() as u64, 1, 0, &[(0, 0, 0, 10)]));
        let report = profiler.report();
        assert_eq!(report.stages[0].processing.count, 1);
        assert_eq!(report.topics[0].samples, bad.len() as u64 + 1);
        assert!(report.to_string().contains("8 malformed"));
    }

    #[test]
    fn the_json_has_stable_names_and_integer_nanoseconds() {
        let mut profiler = Profiler::new(ProfilerConfig {
            stage_names: vec!["sensor".into(), "policy".into()],
            end_to_end_topics: vec!["policy.action".into()],
            deadline_ns: Some(33 * MS),
            ..ProfilerConfig::default()
        });
        profiler.observe(
            "policy.action",
            &header(0, 0, 0, &[(0, 0, 0, 2 * MS), (1, 3 * MS, 4 * MS, 9 * MS)]),
        );
        let json = profiler.report().to_json();
        assert_eq!(json["stages"][1]["name"], "policy");
        assert_eq!(json["stages"][1]["processing"]["p999_ns"], 5 * MS);
        assert_eq!(json["stages"][1]["queueing"]["max_ns"], MS);
        assert_eq!(json["hops"][0]["transport"]["p50_ns"], MS);
        assert_eq!(json["hops"][0]["from_name"], "sensor");
        assert_eq!(json["end_to_end"][0]["topic"], "policy.action");
        assert_eq!(json["end_to_end"][0]["latency"]["mean_ns"], 9 * MS);
        assert_eq!(json["deadline_ns"], 33 * MS);
        assert!(json["stages"][1]["processing"]["p90_ns"].is_u64());
        let keys: Vec<&String> = json.as_object().unwrap().keys().collect();
        assert_eq!(
            keys,
            [
                "deadline_ns",
                "dropped",
                "end_to_end",
                "hops",
                "late",
                "malformed",
                "stages",
                "stale_hops",
                "topics"
            ]
        );
    }

    #[test]
    fn the_table_is_in_milliseconds_and_aligned() {
        let mut profiler = Profiler::new(ProfilerConfig {
            stage_names: vec!["sensor".into(), "policy".into()],
            ..ProfilerConfig::default()
        });
        profiler.observe(
            "policy.action",
            &header(0, 0, 0, &[(0, 0, 0, 2 * MS), (1, 3 * MS, 4 * MS, 9_123_456)]),
        );
        let table = profiler.report().to_string();
        let line = table
            .lines()
            .find(|l| l.starts_with("policy") && l.contains("processing"))
            .unwrap();
        assert!(line.contains("5.123"), "{line}");
        let end = table
            .lines()
            .find(|l| l.contains("end to end") && l.starts_with("policy.action"))
            .unwrap();
        assert!(end.contains("9.123"), "{end}");
        // Every stats line has the same width as its heading line.
        let heading = table.lines().find(|l| l.starts_with("stage")).unwrap();
        let width = heading.chars().count();
        for l in table.lines().filter(|l| l.ends_with(" 1")) {
            assert_eq!(l.chars().count(), width, "{l:?}");
        }
    }
}

mod plot {
    use super::*;
    use sarex_profile::PlotError;

    fn profiler() -> Profiler {
        let stages = 3;
        let synthetic = synthetic(5, stages, 2_000, Delay::Processing(1, 5 * MS));
        let mut profiler = Profiler::new(config(stages));
        feed_all(&mut profiler, &synthetic);
        profiler
    }

    #[test]
    fn svg_and_png_are_written_in_their_formats() {
        let dir = tempfile::tempdir().unwrap();
        let profiler = profiler();

        let svg = dir.path().join("profile.svg");
        profiler.plot(&svg).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg"), "{}", &text[..40.min(text.len())]);
        assert!(text.trim_end().ends_with("</svg>"));
        assert!(text.contains("s1: processing") && text.contains("s2.out: end to end"));
        // The histogram bars: plenty of rectangles in the processing colour.
        assert!(
            text.matches("fill=\"#0072B2\"").count() >= 20,
            "no processing bars"
        );

        let png_path = dir.path().join("profile.PNG");
        profiler.plot(&png_path).unwrap();
        let bytes = std::fs::read(&png_path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut pixels).unwrap();
        assert_eq!(info.width, sarex_profile::PLOT_WIDTH);
        // 3 stage rows, one row of 2 hops, one end-to-end row, plus the title.
        assert_eq!(info.height, 40 + 5 * sarex_profile::PLOT_HEIGHT_PER_PANEL);
        let count = |rgb: [u8; 3]| pixels.chunks(3).filter(|p| *p == rgb).count();
        assert!(count([0, 114, 178]) > 1_000, "processing bars drawn");
        assert!(count([230, 159, 0]) > 1_000, "queueing bars drawn");
        assert!(count([170, 51, 119]) > 1_000, "end-to-end bars drawn");
        // Text is rendered (black pixels other than the markers and frames).
        assert!(count([0, 0, 0]) > 5_000, "text and axes drawn");
        // No temporary file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn an_empty_profiler_still_plots() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.png");
        Profiler::new(ProfilerConfig::default()).plot(&path).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..4], b"\x89PNG");
    }

    #[test]
    fn an_unsupported_extension_is_an_error_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["profile.jpg", "profile", "profile.svg.gz"] {
            let path = dir.path().join(name);
            match profiler().plot(&path) {
                Err(PlotError::UnsupportedExtension { path: p }) => assert_eq!(p, path),
                other => panic!("{name}: {other:?}"),
            }
            assert!(!path.exists());
        }
    }

    #[test]
    fn an_unwritable_path_is_a_write_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("profile.svg");
        let error = profiler().plot(&path).unwrap_err();
        assert!(matches!(error, PlotError::Write { .. }), "{error:?}");
        assert!(error.to_string().contains("missing-dir"));
    }
}
