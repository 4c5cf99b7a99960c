//! The exchange between a daemon and an I/O process, both ends in this process.
use hil_exchange::*;
use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};
use iceoryx2::prelude::*;
use shm_schema::*;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

fn rig(tag: &str) -> String {
    format!("t-{tag}-{}", std::process::id())
}

#[test]
fn frames_cross_in_order_and_the_hot_path_does_not_allocate() {
    let rig = rig("order");
    let daemon_ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let io_ep = Endpoint::new(&rig, "test-io").unwrap();
    let daemon = DaemonLink::open_daemon(&daemon_ep).unwrap();
    let io = IoLink::open_io(&io_ep).unwrap();

    // Warm up: first use of a port may touch lazily initialised state.
    for seq in 0..10 {
        daemon
            .send(&Downlink::new(DOWNLINK_SAMPLE, Header::new(seq, 0, 0), &[]))
            .unwrap();
        while io.try_recv().unwrap().is_some() {}
        io.send(&Uplink::new(UPLINK_STATUS, Header::new(seq, 0, 0)))
            .unwrap();
        while daemon.try_recv().unwrap().is_some() {}
    }

    let n = 20_000u64;
    let mut counted = hil_test_support::alloc_counter::AllocCounts::default();
    for seq in 0..n {
        let (got, c) = count_in_this_thread(|| {
            daemon
                .send(&Downlink::new(
                    DOWNLINK_ACTUATE,
                    Header::new(seq, 1, 2),
                    &[seq as f64],
                ))
                .unwrap();
            daemon
                .send(&Downlink::new(
                    DOWNLINK_SAMPLE,
                    Header::new(seq + 1, 1, 2),
                    &[],
                ))
                .unwrap();
            let a = io.try_recv().unwrap().unwrap();
            let b = io.try_recv().unwrap().unwrap();
            let mut up = Uplink::new(UPLINK_SAMPLE, Header::new(b.header.seq, 3, 4));
            up.set_inputs(&[a.outputs[0]]);
            io.send(&up).unwrap();
            let back = daemon.try_recv().unwrap().unwrap();
            (a, b, back)
        });
        if c.allocs > 0 {
            eprintln!("cycle {seq}: {c:?}");
        }
        counted.allocs += c.allocs;
        let (a, b, back) = got;
        assert_eq!(
            a.kind, DOWNLINK_ACTUATE,
            "actuation must arrive before the next request"
        );
        assert_eq!(b.kind, DOWNLINK_SAMPLE);
        assert_eq!(b.header.seq, seq + 1);
        back.validate().unwrap();
        assert_eq!(back.header.seq, seq + 1);
        assert_eq!(back.inputs(), &[seq as f64]);
    }
    if is_installed() {
        assert_eq!(counted.allocs, 0, "allocations in {n} exchanges");
    } else {
        hil_test_support::skip("allocation check: the counting allocator is not active");
    }
}

#[test]
fn a_second_daemon_on_the_same_rig_is_refused() {
    let rig = rig("second");
    let ep1 = Endpoint::new(&rig, "test-daemon-1").unwrap();
    let ep2 = Endpoint::new(&rig, "test-daemon-2").unwrap();
    let _first = DaemonLink::open_daemon(&ep1).unwrap();
    let err = DaemonLink::open_daemon(&ep2)
        .err()
        .expect("second daemon must be refused");
    assert!(err.to_string().contains("another hil-daemon"), "{err}");
}

/// Same layout as the real Downlink, another schema version in its type name: what a
/// peer built from another release would look like.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("piezo_hil::Downlink.v999")]
#[repr(C)]
struct FutureDownlink {
    raw: [u8; core::mem::size_of::<Downlink>()],
}

#[test]
fn a_peer_of_another_schema_version_cannot_open_the_service() {
    let rig = rig("schema");
    let ep = Endpoint::new(&rig, "test-old").unwrap();
    let names = ServiceNames::new(&rig).unwrap();
    let service_name: ServiceName = names.downlink().as_str().try_into().unwrap();
    let _future = ep
        .node()
        .service_builder(&service_name)
        .publish_subscribe::<FutureDownlink>()
        .open_or_create()
        .unwrap();
    let ep2 = Endpoint::new(&rig, "test-daemon").unwrap();
    let err = DaemonLink::open_daemon(&ep2).err().expect("must refuse");
    let msg = err.to_string();
    assert!(
        matches!(err, ExchangeError::IncompatibleSchema { .. }),
        "{msg}"
    );
    assert!(msg.contains("schema version"), "{msg}");
}

#[test]
fn telemetry_losses_are_counted_from_sequence_gaps() {
    let rig = rig("telemetry");
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let mut publisher = TelemetryPublisher::open(&ep).unwrap();
    let mut sub = TelemetrySubscriber::open(&ep).unwrap();
    let rec = |seq| Telemetry::new(Header::new(seq, 0, 0));
    for seq in [0, 1, 2, 5, 6] {
        publisher.publish(&rec(seq));
    }
    assert_eq!(publisher.pending(), 5, "gathered into one batch");
    publisher.flush();
    assert_eq!(publisher.pending(), 0);
    let mut seen = vec![];
    while let Some(r) = sub.try_recv().unwrap() {
        seen.push(r.header.seq);
    }
    assert_eq!(seen, vec![0, 1, 2, 5, 6]);
    assert_eq!(sub.lost(), 2);
    assert_eq!(publisher.dropped(), 0);
}

#[test]
fn control_requests_are_answered() {
    let rig = rig("control");
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let rig2 = rig.clone();
    let t = std::thread::spawn(move || {
        let ep_d = Endpoint::new(&rig2, "test-daemon").unwrap();
        let server = ControlServer::open(&ep_d).unwrap();
        ready_tx.send(()).unwrap();
        let mut handled = 0;
        while handled == 0 {
            handled = server
                .serve(|req, ans| {
                    let text = req.validated_text().unwrap().to_owned();
                    ans.state = STATE_RUNNING;
                    ans.set_text_lossy(&format!("got {} bytes", text.len()));
                })
                .unwrap();
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    ready_rx.recv().unwrap();
    let ep_c = Endpoint::new(&rig, "test-cli").unwrap();
    let mut client = ControlClient::open(&ep_c).unwrap();
    let ans = client
        .call(
            &ep_c,
            CONTROL_SUBMIT,
            "abc",
            std::time::Duration::from_secs(5),
        )
        .unwrap();
    t.join().unwrap();
    assert_eq!(ans.state, STATE_RUNNING);
    assert_eq!(ans.validated_text().unwrap(), "got 3 bytes");
}
