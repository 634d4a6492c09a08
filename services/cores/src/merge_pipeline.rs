//! Merging robots in parallel (issue 14: the wait behind other robots' merges). The matching
//! step of a merge ([`Localise::run`]) runs on a few merging threads while the aggregator goes
//! on with other robots' scans; admission and the maps stay on the caller's thread
//! ([`AggregatorState::begin_merge`], [`AggregatorState::end_merge`]). A robot's own scans stay
//! in order: while one is being matched its next ones wait, and they are admitted only when it
//! is merged. Scans that need no matching (ground truth, odometry) are merged at once, and so
//! is a scan that comes alone (nothing being matched, no more scans said to be waiting): a
//! hand-over to a merging thread and back costs two thread wake-ups, which on a busy host can
//! each wait for a core, and parallel matching only helps when scans come together.
//!
//! What changes against merging one scan after another: a camera robot's scan that is matched
//! while a laser robot's scan is being merged does not yet see that laser scan (it gets it
//! with its next scan). Nothing else: the same steps in the same order per robot.

use crate::aggregator::{Localise, Localised};
use crate::{AggregatorState, MergeError};
use pose::Pose2;
use proto::RangeScan;
use std::collections::{BTreeMap, VecDeque};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// What became of a submitted scan.
#[derive(Debug)]
pub enum Outcome<T> {
    /// Localised at `pose` and merged.
    Merged {
        /// The scan.
        scan: RangeScan,
        /// Its estimated pose.
        pose: Pose2,
        /// What the caller attached at submission.
        tag: T,
    },
    /// Refused by admission (`service_cores::admission`).
    Refused {
        /// The robot of the key it came on.
        key_robot: String,
        /// The scan.
        scan: RangeScan,
        /// Why.
        error: MergeError,
        /// What the caller attached at submission.
        tag: T,
    },
}

/// A merging thread panicked (a bug): the scan it held and its robot's localiser are lost.
#[derive(Debug, thiserror::Error)]
#[error("a merging thread panicked while matching a scan of robot '{robot}'")]
pub struct MergingThreadPanicked {
    /// The robot whose scan it was.
    pub robot: String,
}

type Job = (String, Localise);
type Done = (String, std::thread::Result<Localised>);

/// A submitted scan waiting for its robot's previous one.
#[derive(Debug)]
struct Waiting<T> {
    key_robot: String,
    scan: RangeScan,
    tag: T,
}

/// The aggregator's state with merging threads beside it.
#[derive(Debug)]
pub struct MergePipeline<T> {
    state: AggregatorState,
    /// The merge's time for the latencies, nanoseconds (the caller's clock).
    clock: fn() -> u64,
    /// Per robot (by the scan's id) with a scan being matched: that scan and its tag.
    in_flight: BTreeMap<String, (RangeScan, T)>,
    /// Per robot, the scans that came while one of its scans was being matched.
    waiting: BTreeMap<String, VecDeque<Waiting<T>>>,
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    workers: Vec<JoinHandle<()>>,
}

impl<T> MergePipeline<T> {
    /// `threads` merging threads (0: every scan is matched on the caller's thread, as
    /// [`AggregatorState::merge`] does). `wake` is called from a merging thread each time a
    /// scan is ready for [`Self::collect`]; `clock` gives the merge's time (nanoseconds).
    pub fn new(
        state: AggregatorState,
        threads: usize,
        clock: fn() -> u64,
        wake: impl Fn() + Send + Sync + 'static,
    ) -> Self {
        let (jobs, job_rx) = channel::<Job>();
        let (done_tx, done) = channel::<Done>();
        let (job_rx, wake) = (Arc::new(Mutex::new(job_rx)), Arc::new(wake));
        let workers = (0..threads)
            .map(|i| {
                let (job_rx, done_tx, wake) = (Arc::clone(&job_rx), done_tx.clone(), Arc::clone(&wake));
                std::thread::Builder::new()
                    .name(format!("merge-{i}"))
                    .spawn(move || work(&job_rx, &done_tx, &*wake))
            })
            .filter_map(Result::ok)
            .collect::<Vec<_>>();
        Self {
            state,
            clock,
            in_flight: BTreeMap::new(),
            waiting: BTreeMap::new(),
            jobs: (!workers.is_empty()).then_some(jobs),
            done,
            workers,
        }
    }

    /// The merged state. While scans are being matched their robots' localisers are out
    /// (their maps and poses are as of their last merged scan).
    pub fn state(&self) -> &AggregatorState {
        &self.state
    }

    /// The state to change: only once nothing is being matched (after [`Self::drain`]).
    pub fn state_mut(&mut self) -> Option<&mut AggregatorState> {
        self.in_flight.is_empty().then_some(&mut self.state)
    }

    /// The merged map's tiles changed since the last call (and forgets them).
    pub fn take_dirty_tiles(&mut self) -> Vec<proto::MapTile> {
        self.state.take_dirty_tiles()
    }

    /// The state, once nothing is being matched (after [`Self::drain`]); the merging threads stop.
    pub fn into_state(mut self) -> Option<AggregatorState> {
        if !self.in_flight.is_empty() {
            return None;
        }
        let empty = AggregatorState::new(config::Localisation::Odometry, 0.0);
        Some(std::mem::replace(&mut self.state, empty))
    }

    /// Scans being matched or waiting behind one of their robot's.
    pub fn busy(&self) -> usize {
        self.in_flight.len() + self.waiting.values().map(VecDeque::len).sum::<usize>()
    }

    /// Takes a scan that came on `key_robot`'s key: merged or refused at once (returned), or
    /// matched on a merging thread (then returned by a later [`Self::collect`]). It is matched
    /// on a merging thread if it needs matching and either `more_coming` (the caller has more
    /// scans waiting) or another scan is being matched; otherwise here.
    pub fn submit(&mut self, key_robot: &str, scan: RangeScan, tag: T, more_coming: bool) -> Vec<Outcome<T>> {
        let mut outcomes = Vec::new();
        let robot = scan.robot_id.clone();
        if self.in_flight.contains_key(&robot) {
            let key_robot = key_robot.to_owned();
            self.waiting
                .entry(robot)
                .or_default()
                .push_back(Waiting { key_robot, scan, tag });
        } else {
            self.start(key_robot, scan, tag, more_coming, &mut outcomes);
        }
        outcomes
    }

    /// The scans matched since the last call, merged now (and what they let start).
    pub fn collect(&mut self) -> Result<Vec<Outcome<T>>, MergingThreadPanicked> {
        let mut outcomes = Vec::new();
        while let Ok(done) = self.done.try_recv() {
            self.finish(done, &mut outcomes)?;
        }
        Ok(outcomes)
    }

    /// Waits until every submitted scan is merged or refused.
    pub fn drain(&mut self) -> Result<Vec<Outcome<T>>, MergingThreadPanicked> {
        let mut outcomes = Vec::new();
        while !self.in_flight.is_empty() {
            let Ok(done) = self.done.recv() else {
                // Every merging thread is gone: nothing in flight can come back.
                let robot = self.in_flight.keys().next().cloned().unwrap_or_default();
                return Err(MergingThreadPanicked { robot });
            };
            self.finish(done, &mut outcomes)?;
        }
        Ok(outcomes)
    }

    fn start(&mut self, key_robot: &str, scan: RangeScan, tag: T, more_coming: bool, outcomes: &mut Vec<Outcome<T>>) {
        let job = match self.state.begin_merge(key_robot, &scan) {
            Ok(job) => job,
            Err(error) => {
                let key_robot = key_robot.to_owned();
                outcomes.push(Outcome::Refused {
                    key_robot,
                    scan,
                    error,
                    tag,
                });
                return;
            }
        };
        let beside = more_coming || !self.in_flight.is_empty();
        let job = match &self.jobs {
            Some(jobs) if job.matches() && beside => match jobs.send((scan.robot_id.clone(), job)) {
                Ok(()) => {
                    self.in_flight.insert(scan.robot_id.clone(), (scan, tag));
                    return;
                }
                // No merging thread left (they only stop when this is dropped): match here.
                Err(std::sync::mpsc::SendError((_, job))) => job,
            },
            _ => job,
        };
        let localised = job.run();
        let pose = self.state.end_merge(&scan, localised, Some((self.clock)()));
        outcomes.push(Outcome::Merged { scan, pose, tag });
    }

    fn finish(&mut self, (robot, result): Done, outcomes: &mut Vec<Outcome<T>>) -> Result<(), MergingThreadPanicked> {
        let Some((scan, tag)) = self.in_flight.remove(&robot) else {
            return Ok(());
        };
        let localised = result.map_err(|_| MergingThreadPanicked { robot: robot.clone() })?;
        let pose = self.state.end_merge(&scan, localised, Some((self.clock)()));
        outcomes.push(Outcome::Merged { scan, pose, tag });
        // The robot's next scans, until one of them is out matching.
        while !self.in_flight.contains_key(&robot)
            && let Some(next) = self.waiting.get_mut(&robot).and_then(VecDeque::pop_front)
        {
            self.start(&next.key_robot, next.scan, next.tag, false, outcomes);
        }
        if self.waiting.get(&robot).is_some_and(VecDeque::is_empty) {
            self.waiting.remove(&robot);
        }
        Ok(())
    }
}

impl<T> Drop for MergePipeline<T> {
    fn drop(&mut self) {
        self.jobs = None;
        for worker in self.workers.drain(..) {
            let _ = worker.join();
        }
    }
}

/// A merging thread: matches jobs until the pipeline is dropped.
fn work(jobs: &Mutex<Receiver<Job>>, done: &Sender<Done>, wake: &(dyn Fn() + Send + Sync)) {
    loop {
        let job = match jobs.lock() {
            Ok(jobs) => jobs.recv(),
            Err(_) => return,
        };
        let Ok((robot, job)) = job else {
            return;
        };
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run()));
        if done.send((robot, result)).is_err() {
            return;
        }
        wake();
    }
}
