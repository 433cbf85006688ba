//! End to end over a real pseudo-terminal: simulator on the master, driver on the slave via tokio-serial.

use std::time::Duration;

use gonio::driver::{Driver, DriverConfig};
use gonio::protocol::command::Pose;
use gonio::sim::{SimConfig, Simulator};
use gonio::transport::serial;

/// Serves a simulator on a new pty from its own thread (virtual clock); returns the slave path.
fn serve_on_pty() -> std::path::PathBuf {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build()
            .unwrap();
        rt.block_on(async move {
            let pty = gonio::sim::pty::open().unwrap();
            tx.send(pty.path.clone()).unwrap();
            let mut sim = Simulator::new(SimConfig::default());
            let _ = gonio::sim::serve(&mut sim, tokio::time::Instant::now(), pty.master).await;
        });
    });
    rx.recv_timeout(Duration::from_secs(10)).unwrap()
}

#[tokio::test]
async fn driver_homes_moves_and_scans_over_a_pseudo_terminal() {
    let path = serve_on_pty();
    let port = serial::open(path.to_str().unwrap(), serial::DEFAULT_BAUD).unwrap();
    // The simulator's clock is virtual but this host's is real: poll the warm-up briskly.
    let cfg = DriverConfig {
        lamp_poll: Duration::from_millis(20),
        ..DriverConfig::default()
    };
    let mut d = Driver::with_config(port, cfg);
    assert_eq!(d.identify(1).await.unwrap().model, "GSP-SIM");
    d.home().await.unwrap();
    d.lamp(true).await.unwrap();
    d.wait_lamp_ready(Duration::from_secs(3600)).await.unwrap();
    d.move_to(Pose {
        inc: 30.0,
        rcv: 20.0,
        tilt: 0.0,
        rot: 45.0,
    })
    .await
    .unwrap();
    let scan = d.scan(Duration::from_millis(110)).await.unwrap();
    assert_eq!(scan.counts.len(), 41);
    assert!(scan.counts.iter().all(|&c| c > 1400));
}

#[test]
fn opening_a_missing_port_names_it() {
    let e = serial::open("/dev/gonio-no-such-port", 38_400).unwrap_err();
    assert!(e.to_string().contains("/dev/gonio-no-such-port"), "{e}");
}
