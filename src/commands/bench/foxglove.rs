//! `sarex bench pipeline --foxglove`: the 30 Hz pipeline with a live Foxglove viewer watching
//! every channel against the same pipeline unwatched, alternating.
//!
//! The watched run serves the view (`--foxglove`'s hook) and runs a viewer in this process: a
//! plain WebSocket client (tungstenite, the one the Foxglove SDK itself uses) that subscribes
//! to every channel advertised and reads, and counts, everything it is sent, decoding nothing.
//! It runs at the stages' priority, on the same two cores: what a researcher's Foxglove on
//! the same laptop does.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::Path;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_attach::{FoxgloveHook, FoxgloveOptions, FoxgloveReport, Hooks, ProfileHook};
use sarex_pipeline::{Pipeline, RunHooks, RunManifest};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{ClientRequestBuilder, Message, WebSocket};

use super::pipeline::{QUICK_STEPS, Trial, bench_options, evaluate, ms, trial, trial_json, verdict};

/// The subprotocol of the Foxglove SDK's server.
const SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// How long the viewer may take to subscribe to every channel before the run starts.
const SUBSCRIBE_WITHIN: Duration = Duration::from_secs(10);
/// The goal: the 30 Hz run's end-to-end p99 with a viewer at most this many times without.
const GOAL: f64 = 1.2;
/// A watched run's viewer must receive at least this share of the run's actions: a viewer that
/// got nothing would make the comparison meaningless.
const MIN_ACTIONS_SEEN: f64 = 0.9;

/// What the viewer received.
#[derive(Debug, Default, Clone)]
struct Seen {
    /// Per topic, (messages, payload bytes).
    topics: BTreeMap<String, (u64, u64)>,
}

impl Seen {
    fn messages(&self) -> u64 {
        self.topics.values().map(|(n, _)| n).sum()
    }
    fn bytes(&self) -> u64 {
        self.topics.values().map(|(_, b)| b).sum()
    }
}

/// The bench's viewer: connects, subscribes to every channel as it is advertised, and counts
/// what arrives until the server closes.
fn view(mut ws: WebSocket<MaybeTlsStream<TcpStream>>) -> anyhow::Result<Seen> {
    let mut topics: Vec<String> = Vec::new();
    let mut seen = Seen::default();
    loop {
        let message = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::ConnectionReset => break,
            Err(e) => return Err(e.into()),
        };
        match message {
            Message::Text(text) => {
                let op: serde_json::Value = serde_json::from_str(&text)?;
                if op["op"] != "advertise" {
                    continue;
                }
                let mut subscriptions = Vec::new();
                for channel in op["channels"].as_array().into_iter().flatten() {
                    subscriptions.push(serde_json::json!({"id": topics.len(), "channelId": channel["id"]}));
                    topics.push(channel["topic"].as_str().unwrap_or("?").to_owned());
                }
                let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                ws.send(Message::text(subscribe.to_string()))?;
            }
            // (MessageData: opcode 1, the subscription id, the log time, the payload)
            Message::Binary(data) if data.len() >= 13 && data[0] == 1 => {
                let id = u32::from_le_bytes([data[1], data[2], data[3], data[4]]) as usize;
                let topic = topics
                    .get(id)
                    .cloned()
                    .unwrap_or_else(|| format!("subscription {id}"));
                let count = seen.topics.entry(topic).or_default();
                count.0 += 1;
                count.1 += (data.len() - 13) as u64;
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    Ok(seen)
}

/// The live view's hook with the viewer attached: the run starts once the viewer has
/// subscribed to every channel.
struct Watched {
    view: FoxgloveHook,
    viewer: Option<JoinHandle<anyhow::Result<Seen>>>,
    seen: Option<anyhow::Result<Seen>>,
}

impl RunHooks for Watched {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        self.view.before_stages(run)?;
        let live = self.view.live().ok_or("the view did not start")?;
        let (url, channels) = (live.url().to_owned(), live.channels());
        let connected = url.parse().map_err(|e| format!("{url}: {e}")).and_then(|uri| {
            let request = ClientRequestBuilder::new(uri).with_sub_protocol(SUBPROTOCOL);
            tungstenite::connect(request).map_err(|e| format!("the viewer cannot connect to {url}: {e}"))
        });
        let (ws, _) = match connected {
            Ok(c) => c,
            Err(e) => {
                self.view.after_stages();
                return Err(e);
            }
        };
        self.viewer = Some(std::thread::spawn(move || view(ws)));
        let start = Instant::now();
        while self.view.live().is_some_and(|l| l.subscriptions() < channels) {
            if start.elapsed() > SUBSCRIBE_WITHIN {
                self.view.after_stages();
                return Err(format!(
                    "the viewer did not subscribe to all {channels} channels within {SUBSCRIBE_WITHIN:?}"
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(())
    }

    fn after_stages(&mut self) {
        self.view.after_stages();
        if let Some(viewer) = self.viewer.take() {
            self.seen = Some(
                viewer
                    .join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("the viewer panicked"))),
            );
        }
    }
}

/// One run with the viewer watching every channel.
fn watched_trial(
    pipeline: &Pipeline,
    rate_hz: f64,
    max_steps: Option<u64>,
    run_dir: &Path,
) -> anyhow::Result<(Trial, FoxgloveReport, Seen)> {
    let options = bench_options(run_dir, max_steps)?;
    let mut profile = ProfileHook::default();
    let mut watched = Watched {
        view: FoxgloveHook::new(FoxgloveOptions {
            announce: false,
            ..FoxgloveOptions::new("127.0.0.1", 0)
        }),
        viewer: None,
        seen: None,
    };
    let run = {
        let mut hooks = Hooks(vec![&mut profile, &mut watched]);
        sarex_pipeline::launch_with(pipeline, &options, &mut hooks)?
    };
    let t = evaluate(run, profile, rate_hz)?;
    let report = watched
        .view
        .report
        .take()
        .ok_or_else(|| anyhow::anyhow!("the view did not run"))??;
    let seen = watched
        .seen
        .take()
        .ok_or_else(|| anyhow::anyhow!("no viewer ran"))??;
    let actions = seen.topics.get("policy.action/foxglove").map_or(0, |c| c.0);
    let published = t.figures.end_to_end.count;
    anyhow::ensure!(
        actions as f64 >= MIN_ACTIONS_SEEN * published as f64,
        "the viewer received {actions} of the run's {published} actions: the view did not keep up"
    );
    Ok((t, report, seen))
}

/// The unwatched and the watched run, alternating, `pairs` times each; a table, the ratio of
/// the median p99s against the goal and, with `json`, one JSON line.
pub fn compare(pipeline: &Pipeline, rate_hz: f64, quick: bool, json: bool, dir: &Path) -> anyhow::Result<()> {
    let steps = quick.then_some(QUICK_STEPS);
    let pairs = if quick { 1 } else { 3 };
    println!(
        "\n## The 30 Hz pipeline with a live Foxglove viewer subscribed to every channel, and without, sensor frame to action, the whole run{}\n",
        super::pipeline::quick_note(quick)
    );
    println!(
        "| pair | viewer | frames | e2e p50 ms | p99 | max | late | dropped | viewer messages | viewer MB/s | dropped for newer | verdict |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    let (mut without, mut with) = (Vec::new(), Vec::new());
    for pair in 0..pairs {
        for watched in [false, true] {
            let run_dir = dir.join(format!(
                "foxglove-{pair}-{}",
                if watched { "with" } else { "without" }
            ));
            let (t, view) = match watched {
                false => (trial(pipeline, rate_hz, None, steps, &run_dir)?, None),
                true => {
                    let (t, report, seen) = watched_trial(pipeline, rate_hz, steps, &run_dir)?;
                    (t, Some((report, seen)))
                }
            };
            let (f, e) = (&t.figures, &t.figures.end_to_end);
            let mb_s = |seen: &Seen| seen.bytes() as f64 / 1e6 / f.span_s.max(1e-9);
            let superseded = |r: &FoxgloveReport| r.superseded.iter().map(|(_, n)| n).sum::<u64>();
            println!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                pair + 1,
                if watched { "one" } else { "none" },
                f.frames,
                ms(e.p50_ns),
                ms(e.p99_ns),
                ms(e.max_ns),
                f.late,
                f.stage_dropped + f.tap_dropped,
                view.as_ref()
                    .map_or("–".into(), |(_, s)| s.messages().to_string()),
                view.as_ref()
                    .map_or("–".into(), |(_, s)| format!("{:.1}", mb_s(s))),
                view.as_ref()
                    .map_or("–".into(), |(r, _)| superseded(r).to_string()),
                verdict(&t.failures)
            );
            match watched {
                false => without.push(e.p99_ns as f64),
                true => with.push(e.p99_ns as f64),
            }
            rows.push(serde_json::json!({
                "pair": pair,
                "viewer": watched,
                "trial": trial_json(&t),
                "viewer_messages": view.as_ref().map(|(_, s)| s.messages()),
                "viewer_bytes": view.as_ref().map(|(_, s)| s.bytes()),
                "viewer_topics": view.as_ref().map(|(_, s)| &s.topics),
                "dropped_for_newer": view.as_ref().map(|(r, _)| superseded(r)),
            }));
        }
    }
    let (a, b) = (super::median(with), super::median(without));
    let ratio = a / b.max(1.0);
    println!(
        "\np99 with a viewer / without: **{ratio:.2}×** (median of {pairs} runs each: {} ms against {} ms); goal ≤ {GOAL}×: {}",
        ms(a as u64),
        ms(b as u64),
        if ratio <= GOAL { "met" } else { "not met" }
    );
    if json {
        println!(
            "{}",
            serde_json::json!({ "pipeline_foxglove": rows, "p99_ratio": ratio })
        );
    }
    Ok(())
}
