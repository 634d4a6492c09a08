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
//! A scan that came after a laser robot's scan waits for that one to be merged too, where laser
//! scans join what the others match against (`AggregatorState::shares_laser_scans`): every
//! robot is localised exactly as if the scans were merged one after another in the order they
//! came. What differs is only the order in which different robots' scans enter the merged map
//! (where two robots' scans meet a cell, the log-odds clamp can make that order show).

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

/// A submitted scan not yet started: behind its robot's previous one, or behind an earlier
/// laser scan.
#[derive(Debug)]
struct Waiting<T> {
    /// Arrival order.
    seq: u64,
    key_robot: String,
    scan: RangeScan,
    tag: T,
}

/// A scan being matched on a merging thread.
#[derive(Debug)]
struct InFlight<T> {
    seq: u64,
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
    in_flight: BTreeMap<String, InFlight<T>>,
    /// Scans that could not start yet, in arrival order.
    waiting: VecDeque<Waiting<T>>,
    /// The next arrival's number.
    next_seq: u64,
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    workers: Vec<JoinHandle<()>>,
    /// Robots whose scan's matching panicked since the last [`Self::take_panicked`].
    panicked: Vec<String>,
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
            waiting: VecDeque::new(),
            next_seq: 0,
            jobs: (!workers.is_empty()).then_some(jobs),
            done,
            workers,
            panicked: Vec::new(),
        }
    }

    /// The robots whose scans' matching panicked since the last call (each such scan was
    /// merged by dead reckoning; the robot's localiser is gone).
    pub fn take_panicked(&mut self) -> Vec<String> {
        std::mem::take(&mut self.panicked)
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

    /// The state as a snapshot, once nothing is being matched (`None` while a scan is: drain
    /// first).
    pub fn snapshot_job(&self) -> Option<crate::aggregator::snapshot::SnapshotJob> {
        self.in_flight.is_empty().then(|| self.state.snapshot_job())
    }

    /// Every robot's settled trajectory rows, taken out of memory
    /// ([`AggregatorState::hand_off_settled_rows`]; scans being matched are not in them yet).
    pub fn hand_off_settled_rows(&mut self) -> Vec<(String, Vec<mapping::TrajectoryRow>)> {
        self.state.hand_off_settled_rows()
    }

    /// The merged map's tiles changed since the last call (and forgets them), with when each
    /// was last reached ([`AggregatorState::take_dirty_tiles_seen`]).
    pub fn take_dirty_tiles_seen(&mut self) -> (Vec<proto::MapTile>, Vec<crate::change_objects::SeenAt>) {
        self.state.take_dirty_tiles_seen()
    }

    /// The state, once nothing is being matched (after [`Self::drain`]); the merging threads stop.
    pub fn into_state(mut self) -> Option<AggregatorState> {
        if !self.in_flight.is_empty() {
            return None;
        }
        let empty = AggregatorState::new(config::Localisation::Odometry, 0.0);
        Some(std::mem::replace(&mut self.state, empty))
    }

    /// Scans being matched or waiting to start.
    pub fn busy(&self) -> usize {
        self.in_flight.len() + self.waiting.len()
    }

    /// Takes a scan that came on `key_robot`'s key: merged or refused at once (returned), or
    /// matched on a merging thread (then returned by a later [`Self::collect`]). It is matched
    /// on a merging thread if it needs matching and either `more_coming` (the caller has more
    /// scans waiting) or another scan is being matched; otherwise here.
    pub fn submit(&mut self, key_robot: &str, scan: RangeScan, tag: T, more_coming: bool) -> Vec<Outcome<T>> {
        let mut outcomes = Vec::new();
        let seq = self.next_seq;
        self.next_seq += 1;
        let key_robot = key_robot.to_owned();
        self.waiting.push_back(Waiting {
            seq,
            key_robot,
            scan,
            tag,
        });
        self.dispatch(more_coming, &mut outcomes);
        outcomes
    }

    /// Starts every waiting scan that may start, in arrival order: its robot has none being
    /// matched and none waiting ahead of it, and where laser scans are shared, no laser scan
    /// that came before it is being matched or waiting and, for a laser scan, every scan that
    /// came before it has started.
    fn dispatch(&mut self, more_coming: bool, outcomes: &mut Vec<Outcome<T>>) {
        let shares = self.state.shares_laser_scans();
        let mut held_robots = std::collections::BTreeSet::new();
        let mut laser_held = false;
        let mut i = 0;
        while i < self.waiting.len() {
            let w = &self.waiting[i];
            let seq = w.seq;
            let laser_ahead = shares
                && (laser_held
                    || self
                        .in_flight
                        .values()
                        .any(|f| f.seq < seq && f.scan.sensor == proto::SensorKind::Laser));
            // A laser scan shared before an earlier scan has started would reach that scan's
            // matcher too soon: it waits until every scan that came before it has started.
            let laser = w.scan.sensor == proto::SensorKind::Laser;
            let earlier_waiting = shares && laser && !held_robots.is_empty();
            let robot = &w.scan.robot_id;
            if laser_ahead || earlier_waiting || held_robots.contains(robot) || self.in_flight.contains_key(robot) {
                laser_held |= laser;
                held_robots.insert(robot.clone());
                i += 1;
                continue;
            }
            let Some(w) = self.waiting.remove(i) else {
                break;
            };
            let more = more_coming || i < self.waiting.len();
            self.start(w, more, outcomes);
        }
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

    fn start(&mut self, w: Waiting<T>, more_coming: bool, outcomes: &mut Vec<Outcome<T>>) {
        let Waiting {
            seq,
            key_robot,
            scan,
            tag,
        } = w;
        let job = match self.state.begin_merge(&key_robot, &scan, (self.clock)()) {
            Ok(job) => job,
            Err(error) => {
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
                    self.in_flight
                        .insert(scan.robot_id.clone(), InFlight { seq, scan, tag });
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
        let Some(InFlight { scan, tag, .. }) = self.in_flight.remove(&robot) else {
            return Ok(());
        };
        let localised = match result {
            Ok(localised) => localised,
            Err(_) => {
                // A bug, not an input to end the service on: the scan is kept (dead reckoned)
                // and the caller told (`take_panicked`).
                self.panicked.push(robot.clone());
                self.state.dead_reckoned(&scan)
            }
        };
        let pose = self.state.end_merge(&scan, localised, Some((self.clock)()));
        outcomes.push(Outcome::Merged { scan, pose, tag });
        self.dispatch(false, outcomes);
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
