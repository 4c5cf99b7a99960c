//! The worked examples of `docs/serial-protocol.md`, checked against the encoder and the
//! decoder: the spec a firmware author reads is the protocol this code speaks.
use hil_daq::protocol::crc::{crc16, CRC16_CHECK};
use hil_daq::protocol::*;

const SPEC: &str = include_str!("../../docs/serial-protocol.md");

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The examples, in the order the spec lists them.
fn examples() -> Vec<(&'static str, Vec<u8>, Vec<u8>)> {
    let mut out = Vec::new();
    let mut p = [0u8; MAX_PAYLOAD];
    let mut w = [0u8; MAX_WIRE];

    let mut c = Command::new(CMD_CONFIGURE, 1, 1, 1);
    c.period_ns = 1_000_000;
    c.watchdog_ms = 50;
    let n = c.write_payload(&mut p);
    let m = encode_command(&c, &mut w);
    out.push(("configure", p[..n].to_vec(), w[..m].to_vec()));

    let mut c = Command::new(CMD_EXCHANGE, 2, 1, 1);
    c.flags = FLAG_APPLY;
    c.outputs[0] = 1_250_000;
    let n = c.write_payload(&mut p);
    let m = encode_command(&c, &mut w);
    out.push(("apply", p[..n].to_vec(), w[..m].to_vec()));

    let c = Command::new(CMD_EXCHANGE, 3, 1, 1);
    let n = c.write_payload(&mut p);
    let m = encode_command(&c, &mut w);
    out.push(("sample", p[..n].to_vec(), w[..m].to_vec()));

    let c = Command::new(CMD_SAFE, 4, 1, 1);
    let n = c.write_payload(&mut p);
    let m = encode_command(&c, &mut w);
    out.push(("safe", p[..n].to_vec(), w[..m].to_vec()));

    let mut r = Reply::to(&Command::new(CMD_EXCHANGE, 2, 1, 1));
    r.cycle = 1;
    r.n_out = 1;
    r.n_in = 1;
    r.outputs[0] = 1_250_000;
    r.inputs[0] = 1_234_567;
    let n = r.write_payload(&mut p);
    let m = encode_reply(&r, &mut w);
    out.push(("reply", p[..n].to_vec(), w[..m].to_vec()));
    out
}

#[test]
fn the_crc_check_value_is_the_catalogue_one() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
    assert_eq!(CRC16_CHECK, 0x29B1);
    assert!(SPEC.contains("0x29B1"));
}

#[test]
fn every_example_in_the_spec_is_what_the_code_sends() {
    for (name, payload, wire) in examples() {
        let p = format!("{name} payload: {}", hex(&payload));
        let w = format!("{name} wire: {}", hex(&wire));
        println!("{p}\n{w}");
        assert!(SPEC.contains(&p), "the spec lacks or misstates `{p}`");
        assert!(SPEC.contains(&w), "the spec lacks or misstates `{w}`");
        // And the wire form decodes back to the payload.
        let mut d = FrameDecoder::new();
        let got: Vec<_> = wire
            .iter()
            .filter_map(|&b| d.push(b).map(|r| r.unwrap().to_vec()))
            .collect();
        assert_eq!(got, vec![payload]);
    }
}
