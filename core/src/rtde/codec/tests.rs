use super::*;
use proptest::prelude::*;

#[test]
fn byte_exact_packets_of_the_rtde_guide() {
    // Request protocol version 2: size 5, 'V', 0x0002.
    assert_eq!(ClientMessage::RequestProtocolVersion(2).encode().unwrap(), [0, 5, b'V', 0, 2]);
    assert_eq!(ClientMessage::GetControllerVersion.encode().unwrap(), [0, 3, b'v']);
    assert_eq!(ClientMessage::Start.encode().unwrap(), [0, 3, b'S']);
    assert_eq!(ClientMessage::Pause.encode().unwrap(), [0, 3, b'P']);
    let setup = ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["timestamp".into(), "actual_q".into()] };
    let mut want = vec![0, 3 + 8 + 18, b'O'];
    want.extend_from_slice(&125.0f64.to_be_bytes());
    want.extend_from_slice(b"timestamp,actual_q");
    assert_eq!(setup.encode().unwrap(), want);
    let reply = ServerMessage::OutputSetup {
        recipe_id: 1,
        entries: vec![RecipeEntry::Field(FieldType::Double), RecipeEntry::Field(FieldType::Vector6d)],
    };
    assert_eq!(reply.encode().unwrap(), [&[0u8, 19, b'O', 1][..], b"DOUBLE,VECTOR6D"].concat());
    assert_eq!(ServerMessage::ProtocolVersion { accepted: true }.encode().unwrap(), [0, 4, b'V', 1]);
    let v = ServerMessage::ControllerVersion { major: 3, minor: 15, bugfix: 7, build: 106331 };
    let bytes = v.encode().unwrap();
    assert_eq!(bytes.len(), 19);
    assert_eq!(&bytes[..7], &[0, 19, b'v', 0, 0, 0, 3]);
    assert_eq!(ServerMessage::decode(&bytes).unwrap(), (v, 19));
}

#[test]
fn recipes_pack_and_unpack() {
    let recipe = Recipe {
        id: 2,
        names: vec!["a".into(), "b".into(), "c".into()],
        types: vec![FieldType::Int32, FieldType::Vector6d, FieldType::Bool],
    };
    let vals = [Value::Int32(-7), Value::Vector6d([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), Value::Bool(true)];
    let d = recipe.pack(&vals).unwrap();
    assert_eq!(d.payload.len(), 4 + 48 + 1);
    assert_eq!(&d.payload[..4], &(-7i32).to_be_bytes());
    assert_eq!(recipe.unpack(&d).unwrap(), vals);
    assert!(matches!(recipe.pack(&vals[..2]), Err(DecodeError::RecipeMismatch { .. })));
    let short = DataPackage { recipe_id: 2, payload: d.payload[..10].to_vec() };
    assert_eq!(recipe.unpack(&short), Err(DecodeError::PayloadLength { expected: 53, got: 10 }));
    let mut bad_bool = d.clone();
    *bad_bool.payload.last_mut().unwrap() = 2;
    assert_eq!(recipe.unpack(&bad_bool), Err(DecodeError::BadBool(2)));
}

#[test]
fn malformed_packets_refused_with_reasons() {
    assert_eq!(ClientMessage::decode(&[0, 2, b'V']), Err(DecodeError::BadSize(2)));
    assert_eq!(ClientMessage::decode(&[0, 3, b'X']), Err(DecodeError::UnknownType(b'X')));
    assert_eq!(ClientMessage::decode(&[0, 4, b'S', 0]), Err(DecodeError::BadLength { kind: b'S', len: 1 }));
    assert_eq!(ClientMessage::decode(&[0, 9, b'V']), Err(DecodeError::Incomplete { needed: 9 }));
    assert_eq!(ClientMessage::decode(&[0, 4, b'I', b',']), Err(DecodeError::BadName));
    assert_eq!(ClientMessage::decode(b"\0\x07Ia,,b"), Err(DecodeError::BadName));
    // ur_rtde's lists end with a comma; the names are the same as without it.
    assert_eq!(ClientMessage::decode(b"\0\x09Iab,cd,"), Ok((ClientMessage::SetupInputs { variables: vec!["ab".into(), "cd".into()] }, 9)));
    let mut nan = vec![0, 12, b'O'];
    nan.extend_from_slice(&f64::NAN.to_be_bytes());
    nan.push(b'x');
    assert_eq!(ClientMessage::decode(&nan), Err(DecodeError::BadFrequency));
    assert!(ServerMessage::decode(&[0, 4, b'O', 1,]).is_ok());
    assert!(matches!(ServerMessage::decode(&[0, 7, b'O', 1, b'F', b'O', b'O']), Err(DecodeError::UnknownFieldType(_))));
    let long = "é".repeat(200);
    let t = TextMessage::new(Level::Info, "x", &long);
    assert!(t.message.len() <= 255 && t.message.is_char_boundary(t.message.len()));
}

#[test]
fn framer_splits_a_stream() {
    let mut bytes = ClientMessage::Start.encode().unwrap();
    bytes.extend(ClientMessage::RequestProtocolVersion(2).encode().unwrap());
    let mut f = Framer::new();
    f.push(&bytes[..4]);
    assert_eq!(f.next_packet().unwrap(), Some((b'S', vec![])));
    assert_eq!(f.next_packet().unwrap(), None);
    f.push(&bytes[4..]);
    assert_eq!(f.next_packet().unwrap(), Some((b'V', vec![0, 2])));
    assert_eq!(f.pending(), 0);
}

fn name() -> impl Strategy<Value = String> {
    "[a-z_0-9]{1,24}"
}

fn text() -> impl Strategy<Value = TextMessage> {
    ("\\PC{0,60}", "\\PC{0,20}", 0u8..4).prop_map(|(m, s, l)| TextMessage::new(Level::from_u8(l).unwrap(), &s, &m))
}

fn data_pkg() -> impl Strategy<Value = DataPackage> {
    (any::<u8>(), proptest::collection::vec(any::<u8>(), 0..300)).prop_map(|(recipe_id, payload)| DataPackage { recipe_id, payload })
}

fn client() -> impl Strategy<Value = ClientMessage> {
    prop_oneof![
        any::<u16>().prop_map(ClientMessage::RequestProtocolVersion),
        Just(ClientMessage::GetControllerVersion),
        (1e-3f64..1e4, proptest::collection::vec(name(), 1..20))
            .prop_map(|(frequency, variables)| ClientMessage::SetupOutputs { frequency, variables }),
        proptest::collection::vec(name(), 1..20).prop_map(|variables| ClientMessage::SetupInputs { variables }),
        Just(ClientMessage::Start),
        Just(ClientMessage::Pause),
        data_pkg().prop_map(ClientMessage::Data),
        text().prop_map(ClientMessage::Text),
    ]
}

fn entry() -> impl Strategy<Value = RecipeEntry> {
    prop_oneof![(0usize..10).prop_map(|i| RecipeEntry::Field(FieldType::ALL[i])), Just(RecipeEntry::NotFound), Just(RecipeEntry::InUse),]
}

fn server() -> impl Strategy<Value = ServerMessage> {
    prop_oneof![
        any::<bool>().prop_map(|accepted| ServerMessage::ProtocolVersion { accepted }),
        any::<[u32; 4]>().prop_map(|[major, minor, bugfix, build]| ServerMessage::ControllerVersion { major, minor, bugfix, build }),
        (any::<u8>(), proptest::collection::vec(entry(), 0..20))
            .prop_map(|(recipe_id, entries)| ServerMessage::OutputSetup { recipe_id, entries }),
        (any::<u8>(), proptest::collection::vec(entry(), 0..20))
            .prop_map(|(recipe_id, entries)| ServerMessage::InputSetup { recipe_id, entries }),
        any::<bool>().prop_map(|accepted| ServerMessage::Start { accepted }),
        any::<bool>().prop_map(|accepted| ServerMessage::Pause { accepted }),
        data_pkg().prop_map(ServerMessage::Data),
        text().prop_map(ServerMessage::Text),
    ]
}

fn value() -> impl Strategy<Value = Value> {
    let f = || any::<f64>().prop_filter("not NaN", |v| !v.is_nan());
    prop_oneof![
        any::<bool>().prop_map(Value::Bool),
        any::<u8>().prop_map(Value::Uint8),
        any::<u32>().prop_map(Value::Uint32),
        any::<u64>().prop_map(Value::Uint64),
        any::<i32>().prop_map(Value::Int32),
        f().prop_map(Value::Double),
        proptest::array::uniform3(f()).prop_map(Value::Vector3d),
        proptest::array::uniform6(f()).prop_map(Value::Vector6d),
        any::<[i32; 6]>().prop_map(Value::Vector6Int32),
        any::<[u32; 6]>().prop_map(Value::Vector6Uint32),
    ]
}

proptest! {
    #[test]
    fn client_messages_round_trip(m in client()) {
        let bytes = m.encode().unwrap();
        prop_assert_eq!(ClientMessage::decode(&bytes).unwrap(), (m, bytes.len()));
    }

    #[test]
    fn server_messages_round_trip(m in server()) {
        let bytes = m.encode().unwrap();
        prop_assert_eq!(ServerMessage::decode(&bytes).unwrap(), (m, bytes.len()));
    }

    #[test]
    fn every_field_type_round_trips_through_a_recipe(vals in proptest::collection::vec(value(), 1..30), id in any::<u8>()) {
        let recipe = Recipe { id, names: (0..vals.len()).map(|i| format!("v{i}")).collect(), types: vals.iter().map(|v| v.field_type()).collect() };
        let d = recipe.pack(&vals).unwrap();
        let (back, _) = ServerMessage::decode(&ServerMessage::Data(d.clone()).encode().unwrap()).unwrap();
        prop_assert_eq!(back, ServerMessage::Data(d.clone()));
        prop_assert_eq!(recipe.unpack(&d).unwrap(), vals);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = ClientMessage::decode(&bytes);
        let _ = ServerMessage::decode(&bytes);
        let mut f = Framer::new();
        f.push(&bytes);
        while let Ok(Some((k, p))) = f.next_packet() {
            let _ = ClientMessage::decode_payload(k, &p);
            let _ = ServerMessage::decode_payload(k, &p);
        }
    }
}
