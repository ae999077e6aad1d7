//! The encoder's `VirtualSpi` driver against plant-sim's `Amt203Server`, in one process, over
//! UDP on 127.0.0.1 with an ephemeral port (never a fixed one). See: #3

use std::sync::{Arc, Mutex};

use polyknee_common::amt203::{Amt203Config, Amt203Device, Counts};
use polyknee_encoder::amt203::{Amt203, NoDelay, VirtualSpi};
use polyknee_plant_sim::amt203_server::Amt203Server;

#[test]
fn virtual_spi_reads_the_served_angle_quantised_to_12_bits() {
    let device = Arc::new(Mutex::new(Amt203Device::default()));
    let server = Amt203Server::spawn("127.0.0.1:0".parse().unwrap(), device.clone()).unwrap();
    let cfg = Amt203Config {
        virtual_addr: server.local_addr().to_string(),
        timeout_ms: 500, // generous: this asserts bytes, not timing
        ..Amt203Config::default()
    };
    let mut enc = Amt203::new(VirtualSpi::from_config(&cfg).unwrap(), NoDelay, &cfg);
    for i in 0..200 {
        let deg = -40.0 + 0.37 * f64::from(i); // a sweep across 0° (the wrap)
        device.lock().unwrap().set_angle_deg(deg);
        assert_eq!(
            enc.read_position(),
            Ok(Counts::from_deg(deg).unwrap()),
            "{deg} deg"
        );
    }
    // set-zero across the link, then a power cycle of the simulated encoder
    device.lock().unwrap().set_angle_deg(30.0);
    assert_eq!(enc.set_zero(), Ok(()));
    device.lock().unwrap().power_cycle();
    assert_eq!(enc.read_position(), Ok(Counts(0)));

    let link = enc.spi().stats();
    assert_eq!((link.timeouts, link.discarded), (0, 0));
    let served = server.stop();
    assert_eq!(served.served, link.exchanges);
    assert_eq!(served.garbage, 0);
    assert_eq!(enc.stats().reads, 201);
}
