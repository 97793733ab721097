//! The soak sampler as launcher hooks ([`SoakHook`]): a live profile of the run, and a thread
//! that every interval reads each stage process's resident memory and open file descriptors
//! from `/proc`, the run's files under `/dev/shm`, and the profile's losses and end-to-end
//! latency over the interval, into [`SoakSample`]s.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_pipeline::{RunHooks, RunManifest};
use sarex_profile::soak::{ProcessSample, SoakSample};

use crate::AttachError;
use crate::profile::{LiveProfile, manifest_config, with_stage_drops};

/// Samples a run every `every` while it goes ([`SoakHook::samples`] once it is over).
pub struct SoakHook {
    every: Duration,
    live: Option<Arc<LiveProfile>>,
    stop: Arc<AtomicBool>,
    sampler: Option<JoinHandle<()>>,
    samples: Arc<Mutex<Vec<SoakSample>>>,
    /// Why sampling failed, if it did.
    failed: Option<AttachError>,
}

impl SoakHook {
    /// A hook sampling every `every`.
    pub fn new(every: Duration) -> SoakHook {
        SoakHook {
            every,
            live: None,
            stop: Arc::new(AtomicBool::new(false)),
            sampler: None,
            samples: Arc::new(Mutex::new(Vec::new())),
            failed: None,
        }
    }

    /// The samples taken, in time order, once the run is over (or why the profile failed).
    pub fn samples(self) -> Result<Vec<SoakSample>, AttachError> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        Ok(std::mem::take(&mut *lock(&self.samples)))
    }
}

impl RunHooks for SoakHook {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let config = manifest_config(run, None);
        let sampler = Sampler {
            run_dir: run.run_dir.clone(),
            prefix: run.prefix.clone(),
            stages: run.stages.clone(),
            end_to_end: config.end_to_end_topics.clone(),
            previous: None,
            previous_processing: vec![None; run.stages.len()],
        };
        let live = Arc::new(LiveProfile::start(run, config, true).map_err(|e| e.to_string())?);
        let (every, stop, samples, shared) =
            (self.every, self.stop.clone(), self.samples.clone(), live.clone());
        let thread = std::thread::Builder::new()
            .name("soak-sampler".into())
            .spawn(move || sampler.run(every, &shared, &stop, &samples))
            .map_err(|e| format!("soak: cannot start the sampler: {e}"))?;
        self.live = Some(live);
        self.sampler = Some(thread);
        Ok(())
    }

    fn after_stages(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.sampler.take()
            && thread.join().is_err()
        {
            self.failed = Some(AttachError::Profiler("the soak sampler panicked".into()));
        }
        if let Some(live) = self.live.take() {
            let stopped = Arc::try_unwrap(live)
                .map_err(|_| AttachError::Profiler("the soak's profile is still shared".into()))
                .and_then(LiveProfile::stop);
            if let Err(e) = stopped {
                self.failed.get_or_insert(e);
            }
        }
    }
}

/// What the sampler thread reads from.
struct Sampler {
    run_dir: PathBuf,
    prefix: String,
    stages: Vec<String>,
    end_to_end: Vec<String>,
    /// The end-to-end histogram at the last sample (the next interval's start).
    previous: Option<hdrhistogram::Histogram<u64>>,
    /// Each stage's processing histogram at the last sample, by stage index.
    previous_processing: Vec<Option<hdrhistogram::Histogram<u64>>>,
}

impl Sampler {
    fn run(
        mut self,
        every: Duration,
        live: &LiveProfile,
        stop: &AtomicBool,
        samples: &Mutex<Vec<SoakSample>>,
    ) {
        let started = Instant::now();
        let mut next = started + every;
        while !stop.load(Ordering::SeqCst) {
            let now = Instant::now();
            if now < next {
                std::thread::sleep((next - now).min(Duration::from_millis(100)));
                continue;
            }
            next += every;
            let sample = self.sample(started.elapsed(), live);
            lock(samples).push(sample);
        }
    }

    fn sample(&mut self, at: Duration, live: &LiveProfile) -> SoakSample {
        let (profiler, drops) = live.snapshot();
        let mut processes = Vec::new();
        for (index, stage) in self.stages.iter().enumerate() {
            let now = profiler.processing_histogram(index as u32);
            let p99 =
                since(now, &mut self.previous_processing[index]).map_or(0, |h| h.value_at_quantile(0.99));
            if let Some(mut process) = process_sample(&self.run_dir, stage) {
                process.processing_p99_ns = p99;
                processes.push(process);
            }
        }
        let (shm_bytes, shm_files) = shm_usage(&self.prefix);
        let now = self
            .end_to_end
            .iter()
            .find_map(|topic| profiler.end_to_end_histogram(topic));
        let window = since(now, &mut self.previous);
        let report = with_stage_drops(profiler, &drops).report();
        let quantile = |q: f64| window.as_ref().map_or(0, |h| h.value_at_quantile(q));
        SoakSample {
            at_s: at.as_secs_f64(),
            processes,
            shm_bytes,
            shm_files,
            dropped: report.dropped,
            late: report.late,
            actions: window.as_ref().map_or(0, |h| h.len()),
            e2e_p50_ns: quantile(0.5),
            e2e_p99_ns: quantile(0.99),
            e2e_max_ns: window.as_ref().map_or(0, |h| h.max()),
        }
    }
}

/// The values recorded since `previous` (the histogram `now` minus it), keeping `now` as the
/// next interval's start; `None` before anything was recorded.
fn since(
    now: Option<&hdrhistogram::Histogram<u64>>,
    previous: &mut Option<hdrhistogram::Histogram<u64>>,
) -> Option<hdrhistogram::Histogram<u64>> {
    let now = now?.clone();
    let mut window = now.clone();
    if let Some(previous) = previous.replace(now) {
        // (the same bounds, and `previous` a prefix of `now`: this cannot fail)
        let _ = window.subtract(&previous);
    }
    Some(window)
}

/// The stage's process (from its pid file in the run directory) as `/proc` has it now.
fn process_sample(run_dir: &Path, stage: &str) -> Option<ProcessSample> {
    let pid: u32 = std::fs::read_to_string(run_dir.join(format!("{stage}.pid")))
        .ok()?
        .trim()
        .parse()
        .ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some(ProcessSample {
        stage: stage.to_owned(),
        pid,
        rss_kib,
        fds,
        processing_p99_ns: 0,
    })
}

/// Bytes allocated to, and number of, the files under `/dev/shm` named with `prefix`.
fn shm_usage(prefix: &str) -> (u64, u64) {
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return (0, 0);
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| e.metadata().ok())
        .fold((0, 0), |(bytes, files), m| (bytes + m.blocks() * 512, files + 1))
}

fn lock<T>(shared: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_read_from_proc() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("me.pid"), std::process::id().to_string()).unwrap();
        let sample = process_sample(dir.path(), "me").expect("this process");
        assert_eq!(sample.pid, std::process::id());
        assert!(sample.rss_kib > 0);
        // stdin, stdout, stderr at least, plus the directory read_dir itself opens
        assert!(sample.fds >= 3, "{sample:?}");
        assert!(process_sample(dir.path(), "absent").is_none());
    }

    #[test]
    fn the_shared_memory_of_a_prefix_is_summed() {
        let prefix = format!("sxsoaktest{}_", std::process::id());
        let path = PathBuf::from(format!("/dev/shm/{prefix}a"));
        std::fs::write(&path, vec![1u8; 10_000]).unwrap();
        let (bytes, files) = shm_usage(&prefix);
        let _ = std::fs::remove_file(&path);
        assert_eq!(files, 1);
        // allocated in whole blocks: at least the bytes written, less than one page more
        assert!((10_000..10_000 + 8192).contains(&bytes), "{bytes}");
    }
}
