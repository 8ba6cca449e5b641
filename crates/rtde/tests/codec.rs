//! Golden bytes for every package type (from UR's RTDE guide, as `struct` packs them), round
//! trips, and random or truncated bytes fed to every parser (a typed error, never a panic).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use proptest::prelude::*;
use truepose_rtde::codec::{self, Framer, Level, Recipe, Reply, Request};
use truepose_rtde::types::{Type, Value, input_type, output_type};

fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
}

fn with_text(head: &str, text: &str) -> Vec<u8> {
    let mut v = hex(head);
    v.extend_from_slice(text.as_bytes());
    v
}

#[test]
fn golden_requests() {
    let cases: Vec<(Request, Vec<u8>)> = vec![
        (Request::ProtocolVersion(2), hex("00 05 56 00 02")),
        (Request::UrcontrolVersion, hex("00 03 76")),
        (
            Request::SetupOutputs { frequency: 500.0, names: vec!["timestamp".into(), "actual_q".into()] },
            with_text("00 1d 4f 407f400000000000", "timestamp,actual_q"),
        ),
        (Request::SetupInputs(vec!["input_int_register_24".into()]), with_text("00 18 49", "input_int_register_24")),
        (Request::Start, hex("00 03 53")),
        (Request::Pause, hex("00 03 50")),
        (Request::Data { recipe: 2, payload: hex("0000000b") }, hex("00 08 55 02 0000000b")),
        (
            Request::Text { message: "hi".into(), source: "tp".into(), level: Level::Info },
            hex("00 0a 4d 02 6869 02 7470 03"),
        ),
    ];
    for (req, bytes) in cases {
        assert_eq!(req.to_bytes(), bytes, "{req:?}");
        assert_eq!(codec::decode_request(&bytes).unwrap(), req);
    }
}

#[test]
fn golden_replies() {
    let cases: Vec<(Reply, Vec<u8>)> = vec![
        (Reply::ProtocolVersion(true), hex("00 04 56 01")),
        (Reply::ProtocolVersion(false), hex("00 04 56 00")),
        (Reply::UrcontrolVersion([5, 11, 1, 108318]), hex("00 13 76 00000005 0000000b 00000001 0001a71e")),
        (
            Reply::SetupOutputs { recipe: 1, types: vec!["DOUBLE".into(), "VECTOR6D".into()] },
            with_text("00 13 4f 01", "DOUBLE,VECTOR6D"),
        ),
        (
            Reply::SetupInputs { recipe: 0, types: vec!["IN_USE".into(), "NOT_FOUND".into()] },
            with_text("00 14 49 00", "IN_USE,NOT_FOUND"),
        ),
        (Reply::Start(true), hex("00 04 53 01")),
        (Reply::Pause(true), hex("00 04 50 01")),
        (
            Reply::Text { message: "boom".into(), source: "C".into(), level: Level::Error },
            hex("00 0b 4d 04 626f6f6d 01 43 01"),
        ),
    ];
    for (rep, bytes) in cases {
        assert_eq!(rep.to_bytes(), bytes, "{rep:?}");
        assert_eq!(codec::decode_reply(&bytes).unwrap(), rep);
    }
    // A data package: timestamp and actual_q (3 + 1 + 8 + 48 = 60 bytes).
    let recipe = Recipe::new(1, vec!["timestamp".into(), "actual_q".into()], vec![Type::Double, Type::Vector6d]);
    let mut fields = Vec::new();
    recipe.pack(&[Value::Double(1.5), Value::Vector6d([0.0, -1.0, 0.5, 0.25, 2.0, -0.125])], &mut fields).unwrap();
    let mut pkg = Vec::new();
    codec::encode_data(1, &fields, &mut pkg);
    let mut golden = hex("00 3c 55 01 3ff8000000000000");
    for v in [0.0f64, -1.0, 0.5, 0.25, 2.0, -0.125] {
        golden.extend_from_slice(&v.to_be_bytes());
    }
    assert_eq!(pkg, golden);
    let Reply::Data { recipe: 1, payload } = codec::decode_reply(&golden).unwrap() else { panic!() };
    assert_eq!(recipe.unpack(&payload).unwrap()[0], Value::Double(1.5));
}

#[test]
fn a_trailing_comma_is_tolerated_and_types_are_catalogued() {
    let bytes = with_text("00 1e 4f 407f400000000000", "timestamp,actual_q,");
    let Request::SetupOutputs { names, .. } = codec::decode_request(&bytes).unwrap() else { panic!() };
    assert_eq!(names, ["timestamp", "actual_q"]);
    assert_eq!(output_type("actual_TCP_pose"), Some(Type::Vector6d));
    assert_eq!(output_type("runtime_state"), Some(Type::Uint32));
    assert_eq!(output_type("robot_mode"), Some(Type::Int32));
    assert_eq!(output_type("safety_status_bits"), Some(Type::Uint32));
    assert_eq!(output_type("output_int_register_47"), Some(Type::Int32));
    assert_eq!(output_type("output_double_register_48"), None);
    assert_eq!(output_type("output_int_register_024"), None);
    assert_eq!(input_type("input_double_register_24"), Some(Type::Double));
    assert_eq!(input_type("actual_q"), None);
}

#[test]
fn the_framer_cuts_packages_split_and_joined_arbitrarily() {
    let mut stream = Vec::new();
    for r in [Reply::ProtocolVersion(true), Reply::UrcontrolVersion([3, 15, 7, 1]), Reply::Start(true)] {
        r.encode(&mut stream);
    }
    for cut in 1..stream.len() {
        let mut f = Framer::new();
        let mut got = Vec::new();
        for part in [&stream[..cut], &stream[cut..]] {
            f.push(part);
            while let Some((k, p)) = f.next_package().unwrap() {
                got.push(codec::decode_reply_parts(k, p).unwrap());
            }
        }
        assert_eq!(got.len(), 3, "cut at {cut}");
    }
}

/// A reader that takes every whole package before it reads again, in reads of at most a chunk,
/// never makes the framer grow, wherever the reads cut the packages (the real-time loop reads so;
/// the allocation test over the RTDE link found one reallocation when a read left a package
/// partly read at the buffer's end).
#[test]
fn the_framer_never_grows_for_a_reader_that_takes_every_package() {
    let mut stream = Vec::new();
    for k in 0..2000u32 {
        let text = Reply::Text { message: format!("cycle {k}: all well"), source: "sim".into(), level: Level::Info };
        text.encode(&mut stream);
        codec::encode_data(1, &[7u8; 173], &mut stream);
    }
    for read in [1000usize, 2999, Framer::CHUNK] {
        let mut f = Framer::new();
        let capacity = f.capacity();
        let mut packages = 0;
        for part in stream.chunks(read) {
            f.push(part);
            while f.next_package().unwrap().is_some() {
                packages += 1;
            }
            assert_eq!(f.capacity(), capacity, "reads of {read} bytes");
        }
        assert_eq!(packages, 4000, "reads of {read} bytes");
    }
}

fn value_strategy() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<bool>().prop_map(Value::Bool),
        any::<u8>().prop_map(Value::Uint8),
        any::<u32>().prop_map(Value::Uint32),
        any::<u64>().prop_map(Value::Uint64),
        any::<i32>().prop_map(Value::Int32),
        (-1e9f64..1e9).prop_map(Value::Double),
        prop::array::uniform3(-1e9f64..1e9).prop_map(Value::Vector3d),
        prop::array::uniform6(-1e9f64..1e9).prop_map(Value::Vector6d),
        prop::array::uniform6(any::<i32>()).prop_map(Value::Vector6Int32),
        prop::array::uniform6(any::<u32>()).prop_map(Value::Vector6Uint32),
    ]
}

fn name() -> impl Strategy<Value = String> {
    "[a-z_0-9]{1,24}"
}

proptest! {
    #[test]
    fn data_packages_round_trip(values in prop::collection::vec(value_strategy(), 1..20), id in 1u8..=255) {
        let types: Vec<Type> = values.iter().map(Value::kind).collect();
        let names = (0..values.len()).map(|i| format!("f{i}")).collect();
        let recipe = Recipe::new(id, names, types);
        let mut fields = Vec::new();
        recipe.pack(&values, &mut fields).unwrap();
        prop_assert_eq!(fields.len(), recipe.size());
        let mut pkg = Vec::new();
        codec::encode_data(id, &fields, &mut pkg);
        let Request::Data { recipe: rid, payload } = codec::decode_request(&pkg).unwrap() else { panic!() };
        prop_assert_eq!(rid, id);
        prop_assert_eq!(recipe.unpack(&payload).unwrap(), values);
    }

    #[test]
    fn setup_packages_round_trip(names in prop::collection::vec(name(), 1..30), f in 1.0f64..500.0, id in any::<u8>()) {
        let req = Request::SetupOutputs { frequency: f, names: names.clone() };
        prop_assert_eq!(codec::decode_request(&req.to_bytes()).unwrap(), req);
        let req = Request::SetupInputs(names.clone());
        prop_assert_eq!(codec::decode_request(&req.to_bytes()).unwrap(), req);
        let rep = Reply::SetupOutputs { recipe: id, types: names.clone() };
        prop_assert_eq!(codec::decode_reply(&rep.to_bytes()).unwrap(), rep);
        let rep = Reply::SetupInputs { recipe: id, types: names };
        prop_assert_eq!(codec::decode_reply(&rep.to_bytes()).unwrap(), rep);
    }

    #[test]
    fn text_messages_round_trip(m in "[ -~]{0,200}", s in "[ -~]{0,40}", l in 0u8..4) {
        let level = [Level::Exception, Level::Error, Level::Warning, Level::Info][l as usize];
        let req = Request::Text { message: m.clone(), source: s.clone(), level };
        prop_assert_eq!(codec::decode_request(&req.to_bytes()).unwrap(), req);
        let rep = Reply::Text { message: m, source: s, level };
        prop_assert_eq!(codec::decode_reply(&rep.to_bytes()).unwrap(), rep);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = codec::decode_request(&bytes);
        let _ = codec::decode_reply(&bytes);
        let mut f = Framer::new();
        f.push(&bytes);
        while let Ok(Some((k, p))) = f.next_package() {
            let _ = codec::decode_request_parts(k, p);
            let _ = codec::decode_reply_parts(k, p);
        }
        let recipe = Recipe::new(1, vec!["a".into(), "b".into()], vec![Type::Vector6d, Type::Int32]);
        let _ = recipe.unpack(&bytes);
    }

    #[test]
    fn truncated_packages_are_typed_errors(cut in 0usize..59) {
        let mut pkg = Vec::new();
        for r in [Reply::UrcontrolVersion([5, 1, 2, 3]), Reply::SetupOutputs { recipe: 1, types: vec!["DOUBLE".into()] }] {
            pkg.clear();
            r.encode(&mut pkg);
            let cut = cut.min(pkg.len() - 1);
            prop_assert!(codec::decode_reply(&pkg[..cut]).is_err());
        }
        let mut d = Vec::new();
        codec::encode_data(1, &[0u8; 56], &mut d);
        let recipe = Recipe::new(1, vec!["t".into(), "q".into()], vec![Type::Double, Type::Vector6d]);
        let Reply::Data { payload, .. } = codec::decode_reply(&d).unwrap() else { panic!() };
        prop_assert!(recipe.unpack(&payload[..cut.min(55)]).is_err());
        prop_assert!(codec::decode_reply(&d[..cut.min(d.len() - 1)]).is_err());
    }
}
