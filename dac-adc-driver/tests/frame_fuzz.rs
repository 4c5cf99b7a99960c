//! Property tests of the frame decoder: whatever bytes arrive, it never panics, never
//! reads past its buffer, and is back in step at the next delimiter; every frame the
//! encoder makes decodes to itself; a single flipped bit is always caught.
use hil_daq::protocol::*;
use proptest::prelude::*;

fn reply_strategy() -> impl Strategy<Value = Reply> {
    (
        prop::sample::select(vec![CMD_CONFIGURE, CMD_EXCHANGE, CMD_SAFE]),
        any::<u16>(),
        any::<u32>(),
        any::<u32>(),
        0..=MAX_WIRE_CHANNELS as u8,
        0..=MAX_WIRE_CHANNELS as u8,
        prop::array::uniform8(any::<i32>()),
        prop::array::uniform8(any::<i32>()),
    )
        .prop_map(|(k, status, seq, cycle, n_out, n_in, mut o, mut i)| {
            for v in &mut o[n_out as usize..] {
                *v = 0;
            }
            for v in &mut i[n_in as usize..] {
                *v = 0;
            }
            Reply {
                kind: k | REPLY_BIT,
                status,
                seq,
                cycle,
                n_out,
                n_in,
                outputs: o,
                inputs: i,
            }
        })
}

fn command_strategy() -> impl Strategy<Value = Command> {
    (
        prop::sample::select(vec![CMD_CONFIGURE, CMD_EXCHANGE, CMD_SAFE]),
        any::<u8>(),
        any::<u32>(),
        0..=MAX_WIRE_CHANNELS as u8,
        0..=MAX_WIRE_CHANNELS as u8,
        any::<u32>(),
        any::<u16>(),
        any::<u64>(),
        prop::array::uniform8(any::<i32>()),
    )
        .prop_map(
            |(kind, flags, seq, n_out, n_in, period_ns, watchdog_ms, seed, mut o)| {
                let mut c = Command::new(kind, seq, n_out, n_in);
                c.flags = flags;
                if kind == CMD_CONFIGURE {
                    c.period_ns = period_ns;
                    c.watchdog_ms = watchdog_ms;
                    c.seed = seed;
                }
                if kind == CMD_SAFE {
                    o = [0; 8];
                }
                for v in &mut o[n_out as usize..] {
                    *v = 0;
                }
                c.outputs = o;
                c
            },
        )
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Vec<u8>, DecodeError>> {
    let mut d = FrameDecoder::new();
    bytes
        .iter()
        .filter_map(|&b| d.push(b).map(|r| r.map(<[u8]>::to_vec)))
        .collect()
}

proptest! {
    #[test]
    fn replies_round_trip(r in reply_strategy()) {
        let mut wire = [0u8; MAX_WIRE];
        let n = encode_reply(&r, &mut wire);
        prop_assert_eq!(wire[n - 1], 0);
        prop_assert!(!wire[..n - 1].contains(&0));
        let frames = decode_all(&wire[..n]);
        prop_assert_eq!(frames.len(), 1);
        let payload = frames[0].clone().unwrap();
        prop_assert_eq!(Reply::parse(&payload).unwrap(), r);
    }

    #[test]
    fn commands_round_trip(c in command_strategy()) {
        let mut wire = [0u8; MAX_WIRE];
        let n = encode_command(&c, &mut wire);
        let frames = decode_all(&wire[..n]);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(Command::parse(frames[0].as_ref().unwrap()).unwrap(), c);
    }

    #[test]
    fn garbage_never_panics_and_the_next_frame_after_a_delimiter_decodes(
        garbage in prop::collection::vec(any::<u8>(), 0..600),
        r in reply_strategy(),
    ) {
        let mut bytes = garbage.clone();
        bytes.push(0);
        let mut wire = [0u8; MAX_WIRE];
        let n = encode_reply(&r, &mut wire);
        bytes.extend_from_slice(&wire[..n]);
        let frames = decode_all(&bytes);
        // Whatever the garbage made, the last frame is the real one, intact.
        let last = frames.last().unwrap().clone().unwrap();
        prop_assert_eq!(Reply::parse(&last).unwrap(), r);
        // A garbage frame that passes the CRC must still parse or be refused without
        // panicking.
        for p in frames[..frames.len() - 1].iter().flatten() {
            let _ = Reply::parse(p);
            let _ = Command::parse(p);
        }
    }

    #[test]
    fn one_flipped_bit_in_a_data_byte_is_always_caught(
        r in reply_strategy(),
        pick in any::<prop::sample::Index>(),
        bit in 0..8u8,
    ) {
        let mut wire = [0u8; MAX_WIRE];
        let n = encode_reply(&r, &mut wire);
        // COBS code bytes steer the framing; flipping one changes the frame's shape, not
        // one bit of it. Flip a data byte, and never into a delimiter.
        let mut code_at = vec![];
        let mut i = 0;
        while i < n - 1 {
            code_at.push(i);
            i += wire[i] as usize;
        }
        let data: Vec<usize> = (0..n - 1).filter(|i| !code_at.contains(i)).collect();
        prop_assume!(!data.is_empty());
        let at = data[pick.index(data.len())];
        wire[at] ^= 1 << bit;
        prop_assume!(wire[at] != 0);
        let frames = decode_all(&wire[..n]);
        prop_assert_eq!(frames.len(), 1);
        prop_assert!(frames[0].is_err(), "a 1-bit error passed the CRC");
    }
}
