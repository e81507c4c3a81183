//! Arbitrary bytes into the RTDE decoder: it must never panic, and it never allocates more
//! than the bytes it was given (every length it reads is bounded by the packet).
#![no_main]
use istar_core::rtde::codec::{ClientMessage, DataPackage, FieldType, Framer, Recipe, ServerMessage};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = ClientMessage::decode(data);
    let _ = ServerMessage::decode(data);
    let mut f = Framer::new();
    for chunk in data.chunks(7) {
        f.push(chunk);
        while let Ok(Some((k, p))) = f.next_packet() {
            assert!(p.len() <= data.len());
            if let Ok(m) = ClientMessage::decode_payload(k, &p) {
                // What decodes encodes back to the same packet.
                let again = m.encode().unwrap();
                assert_eq!(ClientMessage::decode(&again).unwrap().0, m);
            }
            let _ = ServerMessage::decode_payload(k, &p);
        }
        assert!(f.pending() <= data.len());
    }
    let recipe = Recipe { id: 1, names: vec!["a".into(), "b".into()], types: vec![FieldType::Vector6d, FieldType::Bool] };
    let _ = recipe.unpack(&DataPackage { recipe_id: 1, payload: data.to_vec() });
});
