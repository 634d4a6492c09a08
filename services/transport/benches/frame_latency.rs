//! One 1024x768 RGB8 frame from a producer to a consumer: iceoryx2 shared memory (loan, write,
//! send, receive, read) against zenoh TCP on loopback (put, receive), in one run. Prints the
//! median and p99 of each and their ratio. Run: `cargo bench -p transport --bench frame_latency`.
#![allow(clippy::expect_used, clippy::print_stdout)] // a benchmark: failing loudly and printing are its job

use proto::FrameHeader;
use std::time::{Duration, Instant};
use transport::{FrameBus, FramePublisher, FrameSubscriber};

const W: u32 = 1024;
const H: u32 = 768;
const ROUNDS: usize = 300;

fn percentiles(mut samples: Vec<Duration>) -> (Duration, Duration) {
    samples.sort();
    (samples[samples.len() / 2], samples[(samples.len() * 99) / 100])
}

fn iceoryx2_rounds() -> Vec<Duration> {
    let bus = FrameBus::new(&format!("omnirange_bench_{}_", std::process::id())).expect("bus");
    let mut subscriber = FrameSubscriber::open(&bus, "bench", "r1", W, H).expect("subscriber");
    let publisher = FramePublisher::open(&bus, "bench", "r1", W, H).expect("publisher");
    let mut out = Vec::with_capacity(ROUNDS);
    for k in 0..ROUNDS as u64 + 20 {
        let start = Instant::now();
        publisher
            .publish(FrameHeader::rgb8("r1", k, 0, W, H), |pixels| {
                pixels[0] = k as u8;
                Ok::<(), String>(())
            })
            .expect("publish");
        let first = subscriber
            .try_receive(|_, pixels| pixels[0])
            .expect("receive")
            .expect("frame");
        let elapsed = start.elapsed();
        assert_eq!(first, k as u8);
        if k >= 20 {
            out.push(elapsed);
        }
    }
    out
}

fn zenoh_rounds() -> Vec<Duration> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let (a, b) = transport::loopback_pair().await.expect("loopback sessions");
        let subscriber = b.declare_subscriber("bench/frame").await.expect("subscriber");
        let frame = vec![7u8; (W * H * 3) as usize];
        // Wait until the sessions see each other.
        loop {
            a.put("bench/frame", frame.clone()).await.expect("put");
            if tokio::time::timeout(Duration::from_millis(200), subscriber.recv_async())
                .await
                .is_ok()
            {
                break;
            }
        }
        while subscriber.try_recv().ok().flatten().is_some() {}
        let mut out = Vec::with_capacity(ROUNDS);
        for k in 0..ROUNDS + 20 {
            let start = Instant::now();
            a.put("bench/frame", frame.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .expect("put");
            let sample = subscriber.recv_async().await.expect("receive");
            let first = sample.payload().to_bytes()[0];
            let elapsed = start.elapsed();
            assert_eq!(first, 7);
            if k >= 20 {
                out.push(elapsed);
            }
        }
        out
    })
}

fn main() {
    let (ice_median, ice_p99) = percentiles(iceoryx2_rounds());
    let (zen_median, zen_p99) = percentiles(zenoh_rounds());
    println!("1024x768 RGB8 frame, {ROUNDS} rounds each, producer -> consumer in one process");
    println!("iceoryx2 shared memory: median {ice_median:?}, p99 {ice_p99:?}");
    println!("zenoh TCP loopback:     median {zen_median:?}, p99 {zen_p99:?}");
    println!(
        "ratio zenoh / iceoryx2:  median {:.0}x, p99 {:.0}x",
        zen_median.as_secs_f64() / ice_median.as_secs_f64(),
        zen_p99.as_secs_f64() / ice_p99.as_secs_f64()
    );
}
