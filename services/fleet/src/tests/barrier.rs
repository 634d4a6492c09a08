//! Lock step's fleet-wide barrier with real drivers on iceoryx2: a driver whose consumer is
//! quick waits for the one whose consumer is slow.

use super::*;
use crate::sim_barrier::LEAD_FRAMES;
use proto::FrameAck;
use transport::{AckPublisher, FrameBus, FrameSubscriber};

/// A consumer of `robot`'s frames that holds each for `hold` before acknowledging it; returns
/// when each frame arrived.
fn consumer(prefix: String, robot: &'static str, hold: Duration) -> JoinHandle<Vec<Instant>> {
    std::thread::spawn(move || {
        let scenario = scenario();
        let sim = world::Simulation::new(scenario.clone());
        let index = sim.robot_index(robot).expect("robot");
        let g = sim.robots[index].camera().geometry;
        let fleet = &scenario.fleet.name;
        let bus = FrameBus::new(&prefix).expect("bus");
        let mut frames = FrameSubscriber::open(&bus, fleet, robot, g.width_px, g.height_px).expect("frames");
        let acks = AckPublisher::open(&bus, fleet, robot).expect("acks");
        let mut arrived = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(120);
        while (arrived.len() as u64) < sim.frame_count && Instant::now() < deadline {
            match frames.try_receive(|header, _| header.seq).expect("frame") {
                Some(seq) if seq == arrived.len() as u64 => {
                    arrived.push(Instant::now());
                    std::thread::sleep(hold);
                    let ack = FrameAck {
                        consumer_id: 1,
                        next_seq: seq + 1,
                    };
                    acks.send(ack).expect("ack");
                }
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        arrived
    })
}

#[test]
fn a_driver_whose_consumer_is_quick_never_sends_more_than_a_frame_ahead_of_the_slowest() {
    let h = Harness::new("barrier");
    let gate = h.dir.join("start");
    let sims = Shutdown::new();
    let slow = consumer(h.prefix.clone(), "t1", Duration::from_millis(40));
    let quick = consumer(h.prefix.clone(), "r1", Duration::ZERO);
    let drivers = [h.sim_gated("t1", &sims, &gate), h.sim_gated("r1", &sims, &gate)];
    for name in ["sim-t1", "sim-r1"] {
        let ready = h.report(name).ready_path();
        let since = Instant::now();
        while !ready.exists() {
            assert!(since.elapsed() < Duration::from_secs(60), "{name} not ready");
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    std::fs::write(&gate, b"").expect("gate");
    let driven: Vec<_> = drivers.into_iter().map(|d| d.join().expect("driver")).collect();
    let (slow, quick) = (slow.join().expect("slow"), quick.join().expect("quick"));
    assert!(driven.iter().all(|d| d.done), "{driven:?}");
    assert_eq!(slow.len(), quick.len());
    // r1 sends frame k only once t1 acknowledged frame k - LEAD - 1, which it did after it
    // arrived (and was held 40 ms): without the barrier r1 would finish its route while t1 is
    // at its start.
    let lead = LEAD_FRAMES as usize + 1;
    for k in lead..quick.len() {
        assert!(
            quick[k] > slow[k - lead],
            "r1's frame {k} came before t1's frame {}: {driven:?}",
            k - lead
        );
    }
    assert!(driven[1].barrier.waits > 0, "{:?}", driven[1]);
    assert_eq!(driven[1].barrier.stalled_passed, 0, "{:?}", driven[1]);
}
