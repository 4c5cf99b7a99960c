//! Pins the shared-memory layout: a change here is a change of the contract and needs a
//! new SCHEMA_VERSION (and new type names).
use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use shm_schema::*;

#[test]
fn header_layout() {
    assert_eq!(size_of::<Header>(), 32);
    assert_eq!(align_of::<Header>(), 8);
    assert_eq!(offset_of!(Header, magic), 0);
    assert_eq!(offset_of!(Header, schema_version), 4);
    assert_eq!(offset_of!(Header, seq), 8);
    assert_eq!(offset_of!(Header, t_sent_ns), 16);
    assert_eq!(offset_of!(Header, t_ref_ns), 24);
}

#[test]
fn downlink_layout() {
    assert_eq!(size_of::<Downlink>(), 88);
    assert_eq!(offset_of!(Downlink, header), 0);
    assert_eq!(offset_of!(Downlink, kind), 32);
    assert_eq!(offset_of!(Downlink, n_outputs), 36);
    assert_eq!(offset_of!(Downlink, period_ns), 40);
    assert_eq!(offset_of!(Downlink, seed), 48);
    assert_eq!(offset_of!(Downlink, outputs), 56);
}

#[test]
fn uplink_layout() {
    assert_eq!(size_of::<Uplink>(), 288);
    assert_eq!(offset_of!(Uplink, kind), 32);
    assert_eq!(offset_of!(Uplink, status), 36);
    assert_eq!(offset_of!(Uplink, n_inputs), 40);
    assert_eq!(offset_of!(Uplink, n_outputs), 44);
    assert_eq!(offset_of!(Uplink, actuations), 48);
    assert_eq!(offset_of!(Uplink, faults), 56);
    assert_eq!(offset_of!(Uplink, inputs), 64);
    assert_eq!(offset_of!(Uplink, outputs_applied), 96);
    assert_eq!(offset_of!(Uplink, source), 128);
    assert_eq!(offset_of!(Uplink, input_channels), 160);
    assert_eq!(offset_of!(Uplink, output_channels), 224);
}

#[test]
fn channel_info_layout() {
    assert_eq!(size_of::<ChannelInfo>(), 16);
    assert_eq!(align_of::<ChannelInfo>(), 1);
    assert_eq!(offset_of!(ChannelInfo, role), 0);
    assert_eq!(offset_of!(ChannelInfo, unit), 1);
    assert_eq!(offset_of!(ChannelInfo, name), 4);
}

#[test]
fn telemetry_layout() {
    assert_eq!(size_of::<Telemetry>(), 160);
    assert_eq!(offset_of!(Telemetry, t), 32);
    assert_eq!(offset_of!(Telemetry, e), 64);
    assert_eq!(offset_of!(Telemetry, wake_latency_ns), 72);
    assert_eq!(offset_of!(Telemetry, sample_to_actuation_ns), 96);
    assert_eq!(offset_of!(Telemetry, missed_samples), 112);
    assert_eq!(offset_of!(Telemetry, flags), 120);
}

#[test]
fn telemetry_batch_layout() {
    assert_eq!(TELEMETRY_BATCH, 128);
    assert_eq!(offset_of!(TelemetryBatch, len), 0);
    assert_eq!(offset_of!(TelemetryBatch, records), 8);
    assert_eq!(size_of::<TelemetryBatch>(), 8 + 128 * 160);
}

#[test]
fn control_layout() {
    assert_eq!(offset_of!(ControlRequest, command), 32);
    assert_eq!(offset_of!(ControlRequest, len), 36);
    assert_eq!(offset_of!(ControlRequest, run_id), 40);
    assert_eq!(offset_of!(ControlRequest, text), 48);
    assert_eq!(size_of::<ControlRequest>(), 48 + MAX_EXPERIMENT_BYTES);
    assert_eq!(offset_of!(ControlAnswer, code), 32);
    assert_eq!(offset_of!(ControlAnswer, cycles_done), 40);
    assert_eq!(offset_of!(ControlAnswer, len), 72);
    assert_eq!(offset_of!(ControlAnswer, run_id), 80);
    assert_eq!(offset_of!(ControlAnswer, text), 88);
    assert_eq!(size_of::<ControlAnswer>(), 88 + MAX_ANSWER_BYTES);
}

#[test]
fn type_names_carry_the_schema_version() {
    let suffix = format!(".v{SCHEMA_VERSION}");
    // SAFETY-free: type_name is an associated fn of the ZeroCopySend derive.
    let names = unsafe {
        [
            Header::type_name(),
            Downlink::type_name(),
            Uplink::type_name(),
            Telemetry::type_name(),
            ControlRequest::type_name(),
            ControlAnswer::type_name(),
        ]
    };
    for name in names {
        assert!(name.ends_with(&suffix), "{name} must end with {suffix}");
        assert!(name.starts_with("piezo_hil::"), "{name}");
    }
}
