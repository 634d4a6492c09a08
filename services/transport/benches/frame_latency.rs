//! One 1024x768 RGB8 frame from a producer to a consumer: iceoryx2 shared memory (loan, write,
//! send, receive, read; the loan written in place, zero-filled first as before, or copied in
//! by iceoryx2's safe write) against zenoh TCP on loopback (put, receive), in one run. Prints
//! the median and p99 of each and the ratios. Run: `cargo bench -p transport --bench frame_latency`.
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

/// How the producer fills the loan.
#[derive(Clone, Copy)]
enum Fill {
    /// `publish`: the uninitialised loan written in place (here one byte: the hand-off cost).
    InPlace,
    /// What `publish` did before: zero the whole loan first (iceoryx2's safe `loan_slice`).
    ZeroFilled,
    /// `publish_copy`: iceoryx2's safe initialising write of a frame already in memory.
    SafeCopy,
}

fn iceoryx2_rounds(fill: Fill) -> Vec<Duration> {
    let bus = FrameBus::new(&format!("omnirange_bench_{}_", std::process::id())).expect("bus");
    let mut subscriber = FrameSubscriber::open(&bus, "bench", "r1", W, H).expect("subscriber");
    let publisher = FramePublisher::open(&bus, "bench", "r1", W, H).expect("publisher");
    let mut frame = vec![7u8; (W * H * 3) as usize];
    let mut out = Vec::with_capacity(ROUNDS);
    for k in 0..ROUNDS as u64 + 20 {
        let header = FrameHeader::rgb8("r1", k, 0, W, H);
        frame[0] = k as u8;
        let start = Instant::now();
        match fill {
            Fill::InPlace | Fill::ZeroFilled => publisher
                .publish(header, |pixels| {
                    if matches!(fill, Fill::ZeroFilled) {
                        pixels.fill(0);
                    }
                    pixels[0] = k as u8;
                    Ok::<(), String>(())
                })
                .expect("publish"),
            Fill::SafeCopy => publisher.publish_copy(header, &frame).expect("publish"),
        }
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
    drop((subscriber, publisher, bus));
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
        let subscriber = transport::subscribe(&b, "bench/frame").await.expect("subscriber");
        let frame = vec![7u8; (W * H * 3) as usize];
        // Wait until the sessions see each other.
        loop {
            transport::publish_bytes(&a, "bench/frame", frame.clone())
                .await
                .expect("put");
            if tokio::time::timeout(Duration::from_millis(200), subscriber.recv())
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
            transport::publish_bytes(&a, "bench/frame", frame.clone())
                .await
                .expect("put");
            let sample = subscriber.recv().await.expect("receive");
            let first = sample.payload()[0];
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
    let fills = [
        ("uninitialised loan, written in place (publish)", Fill::InPlace),
        ("zero-filled loan (the old safe path)", Fill::ZeroFilled),
        ("safe initialising copy (publish_copy)", Fill::SafeCopy),
    ];
    let ice: Vec<_> = fills
        .iter()
        .map(|&(name, fill)| (name, percentiles(iceoryx2_rounds(fill))))
        .collect();
    let (zen_median, zen_p99) = percentiles(zenoh_rounds());
    println!("1024x768 RGB8 frame, {ROUNDS} rounds each, producer -> consumer in one process");
    println!("zenoh TCP loopback: median {zen_median:?}, p99 {zen_p99:?}");
    for (name, (median, p99)) in ice {
        println!(
            "iceoryx2, {name}: median {median:?}, p99 {p99:?}; zenoh / this: median {:.0}x, p99 {:.0}x",
            zen_median.as_secs_f64() / median.as_secs_f64(),
            zen_p99.as_secs_f64() / p99.as_secs_f64()
        );
    }
}
