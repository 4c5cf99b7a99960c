use shm_schema::*;

#[test]
fn a_frame_of_another_schema_version_is_refused_by_name() {
    let mut h = Header::new(7, 1, 2);
    h.schema_version = SCHEMA_VERSION + 1;
    let up = Uplink::new(UPLINK_SAMPLE, h);
    let err = up.validate().unwrap_err();
    assert!(matches!(err, FrameError::SchemaVersion { found, .. } if found == SCHEMA_VERSION + 1));
    let msg = err.to_string();
    assert!(
        msg.contains("Uplink") && msg.contains("schema version"),
        "{msg}"
    );
}

#[test]
fn nan_samples_are_refused_with_channel_index() {
    let mut up = Uplink::new(UPLINK_SAMPLE, Header::new(1, 0, 0));
    up.set_inputs(&[1.0, f64::NAN]);
    let msg = up.validate().unwrap_err().to_string();
    assert!(msg.contains("Uplink.inputs[1]"), "{msg}");
}

#[test]
fn unknown_kind_and_channel_count_are_refused() {
    let mut d = Downlink::new(DOWNLINK_ACTUATE, Header::new(1, 0, 0), &[0.5]);
    assert!(d.validate().is_ok());
    d.kind = 99;
    assert!(d
        .validate()
        .unwrap_err()
        .to_string()
        .contains("Downlink.kind"));
    d.kind = DOWNLINK_ACTUATE;
    d.n_outputs = 9;
    assert!(d.validate().unwrap_err().to_string().contains("n_outputs"));
    let mut h = Header::new(1, 0, 0);
    h.magic = 0;
    assert!(matches!(
        Uplink::new(UPLINK_SAMPLE, h).validate(),
        Err(FrameError::BadMagic { .. })
    ));
}

#[test]
fn texts_round_trip_and_long_answers_are_cut_not_lost() {
    let mut req = ControlRequest::new(1, CONTROL_SUBMIT, 0);
    req.set_text("rate_hz = 1000\n").unwrap();
    assert_eq!(req.validated_text().unwrap(), "rate_hz = 1000\n");
    assert!(req.set_text(&"x".repeat(MAX_EXPERIMENT_BYTES + 1)).is_err());

    let mut ans = ControlAnswer::empty(1);
    ans.set_text_lossy(&"é".repeat(MAX_ANSWER_BYTES));
    let t = ans.validated_text().unwrap();
    assert!(t.ends_with("[cut]") && t.len() <= MAX_ANSWER_BYTES);
}

#[test]
fn rig_names_are_checked_and_namespace_services() {
    let a = ServiceNames::new("stage-1").unwrap();
    let b = ServiceNames::new("stage_2").unwrap();
    assert_ne!(a.downlink(), b.downlink());
    assert!(a.control().starts_with("piezo-hil/stage-1/"));
    assert!(ServiceNames::new("a/b").is_err());
    assert!(ServiceNames::new("").is_err());
}

#[test]
fn the_retired_load_and_start_commands_are_refused() {
    // A client that still loads and starts in two requests must be told, not obeyed.
    for command in [1, 2] {
        let req = ControlRequest::new(1, command, 0);
        assert!(matches!(
            req.validated_text(),
            Err(FrameError::UnknownKind {
                field: "command",
                ..
            })
        ));
    }
    assert!(ControlRequest::new(1, CONTROL_SUBMIT, 0)
        .validated_text()
        .is_ok());
}
