//! Every code round-trips in both directions, and a code a newer daemon might send decodes as
//! unknown, not as another meaning.

use microgrip_wire::*;

#[test]
fn modes_round_trip_by_code_and_name() {
    for m in Mode::ALL {
        assert_eq!(Mode::from_code(m.code()), Some(m));
        assert_eq!(Mode::from_name(m.name()), Some(m));
        assert_eq!(m.name().parse::<Mode>(), Ok(m));
    }
    assert_eq!(Mode::from_code(5), None);
    assert_eq!(mode_name(200), "unknown mode 200");
    assert!("pid".parse::<Mode>().unwrap_err().contains("hac-lac"));
}

#[test]
fn index_is_the_position_in_all() {
    // Tables indexed by mode or by arm rely on it: distinct, dense, in ALL's order.
    for (i, m) in Mode::ALL.into_iter().enumerate() {
        assert_eq!(m.index(), i, "{m}");
    }
    assert_eq!((Arm::Left.index(), Arm::Right.index()), (0, 1));
    assert_eq!(Arm::COUNT, 2);
    for (i, k) in CommandKind::ALL.into_iter().enumerate() {
        assert_eq!(k.index(), i, "{k}");
    }
}

#[test]
fn faults_round_trip_and_unknown_codes_stay_unknown() {
    for code in FaultCode::KNOWN {
        for arm in [None, Some(Arm::Left), Some(Arm::Right)] {
            let f = Fault::new(code, arm).with_detail(5);
            let (c, a, d) = Fault::encode(Some(f));
            assert_eq!(Fault::decode(c, a, d), Some(f));
        }
        assert_eq!(FaultCode::from_code(code.code()), Some(code));
    }
    assert_eq!(Fault::decode(0, 1, 0), None, "code 0 is no fault");
    let newer = Fault::decode(77, 2, 0).unwrap();
    assert_eq!(newer.code, FaultCode::Unknown(77));
    assert_eq!(newer.to_string(), "unknown fault 77 (right)");
    assert_eq!(
        Fault::new(FaultCode::StaleSample, Some(Arm::Left)).to_string(),
        "stale-sample (left)"
    );
    let io = Fault::new(FaultCode::IoRead, Some(Arm::Right)).with_detail(19);
    assert!(io.to_string().starts_with("io-read (right): "), "{io}");
    // Every known code is distinct.
    let mut codes: Vec<u16> = FaultCode::KNOWN.iter().map(|f| f.code()).collect();
    codes.dedup();
    assert_eq!(codes.len(), FaultCode::KNOWN.len());
}

#[test]
fn reasons_round_trip_and_unknown_codes_stay_unknown() {
    for r in Reason::KNOWN {
        assert_eq!(Reason::from_code(r.code()), Some(r));
        let reply = Reply::rejected(3, r);
        assert_eq!(reply.outcome(), Err(Rejection::new(r)));
    }
    // What the rejection was measured against crosses the wire with it.
    let range = Rejection::new(Reason::OutOfRange).with_limit(Some(Arm::Right), 7.0, -5.0, 5.0);
    let back = Reply::from_bytes(Reply::rejected(4, range).as_bytes()).unwrap();
    assert_eq!(back.outcome(), Err(range));
    assert!(
        range.to_string().contains(
            "the right arm's deflection 7 um is outside the configured stroke: -5 to 5 um"
        ),
        "{range}"
    );
    let fault = Fault::new(FaultCode::StrokeExceeded, Some(Arm::Left));
    let faulted = Rejection::new(Reason::Faulted).with_fault(fault);
    let back = Reply::from_bytes(Reply::rejected(5, faulted).as_bytes()).unwrap();
    assert_eq!(back.outcome(), Err(faulted));
    assert!(
        faulted.to_string().contains("stroke-exceeded (left)"),
        "{faulted}"
    );
    assert_eq!(Reason::from_code(0), None);
    assert_eq!(Reason::from_code(250), Some(Reason::Unknown(250)));
    assert!(
        Reason::Unknown(250)
            .text()
            .contains("unknown reason code 250")
    );
    assert_eq!(Reply::accepted(3, 99).outcome(), Ok(99));
}

#[test]
fn rt_flag_names_round_trip_and_unknown_bits_are_named() {
    for (bit, name) in rt_flags::NAMES {
        assert_eq!(rt_flags::bit_of(name), Some(bit));
        assert_eq!(rt_flags::names(bit), vec![name.to_string()]);
    }
    assert_eq!(rt_flags::names(1 << 20), vec!["unknown-bit-20".to_string()]);
}

#[test]
fn command_kinds_and_shaping_round_trip() {
    for k in CommandKind::ALL {
        assert_eq!(CommandKind::from_code(k.code()), Some(k));
    }
    assert_eq!(CommandKind::from_code(0), None);
    assert_eq!(CommandKind::from_code(99), None);
    for s in Shaping::ALL {
        assert_eq!(Shaping::from_code(s.code()), Some(s));
        assert_eq!(Shaping::from_name(s.name()), Some(s));
    }
    assert_eq!(Shaping::from_code(3), None);
}

#[test]
fn gripper_names_and_quoting() {
    assert!(services::check_gripper_name("rig-2_a").is_ok());
    assert!(services::check_gripper_name("").is_err());
    let long = "x".repeat(40_000_000);
    let e = services::check_gripper_name(&long).unwrap_err();
    assert!(
        e.len() < 200,
        "the message quotes a bounded prefix: {} bytes",
        e.len()
    );
    assert!(e.contains("40000000 characters"), "{e}");
}

#[test]
fn a_service_path_gives_back_its_gripper() {
    use microgrip_wire::services::{Service, gripper_of_service, service_path};
    for s in [
        Service::State,
        Service::Telemetry,
        Service::Command,
        Service::Stop,
    ] {
        assert_eq!(
            gripper_of_service(&service_path("rig-2", s), s),
            Some("rig-2")
        );
    }
    let telemetry = service_path("rig", Service::Telemetry);
    assert_eq!(gripper_of_service(&telemetry, Service::State), None);
    assert_eq!(
        gripper_of_service("microgrip/a b/state", Service::State),
        None
    );
    assert_eq!(gripper_of_service("other/rig/state", Service::State), None);
    assert_eq!(gripper_of_service("microgrip//state", Service::State), None);
}
