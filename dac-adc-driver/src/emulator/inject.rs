//! Faults the emulator injects, each at the n-th reply it sends (counted from 1 over the
//! emulator's life): `corrupt@N`, `truncate@N`, `duplicate@N`, `stall@N:MS`, `vanish@N`.

/// One kind of fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Flip the bits of one byte in the middle of the reply (CRC catches it).
    Corrupt,
    /// Send only the first half of the reply, without its delimiter.
    Truncate,
    /// Send the reply twice.
    Duplicate,
    /// Do not answer, and do not read the line, for this many ms.
    Stall(u64),
    /// Close the line and exit, as an unplugged USB board.
    Vanish,
}

/// A fault at a reply number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Injection {
    /// Reply number, from 1.
    pub at: u64,
    /// What happens to it.
    pub fault: Fault,
}

/// A `--inject` list that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("--inject item {item:?}: {why} (use corrupt@N, truncate@N, duplicate@N, stall@N:MS or vanish@N)")]
pub struct InjectionParseError {
    /// The item.
    pub item: String,
    /// What is wrong.
    pub why: &'static str,
}

impl Injection {
    /// Parses a comma-separated list.
    pub fn parse_list(s: &str) -> Result<Vec<Injection>, InjectionParseError> {
        s.split(',')
            .filter(|i| !i.trim().is_empty())
            .map(|item| {
                let item = item.trim();
                let err = |why| InjectionParseError {
                    item: item.to_owned(),
                    why,
                };
                let (kind, rest) = item.split_once('@').ok_or_else(|| err("no @"))?;
                let (at, arg) = match rest.split_once(':') {
                    Some((a, b)) => (a, Some(b)),
                    None => (rest, None),
                };
                let at: u64 = at.parse().map_err(|_| err("reply number not an integer"))?;
                if at == 0 {
                    return Err(err("reply numbers start at 1"));
                }
                let fault = match (kind, arg) {
                    ("corrupt", None) => Fault::Corrupt,
                    ("truncate", None) => Fault::Truncate,
                    ("duplicate", None) => Fault::Duplicate,
                    ("vanish", None) => Fault::Vanish,
                    ("stall", Some(ms)) => {
                        Fault::Stall(ms.parse().map_err(|_| err("stall needs :MS"))?)
                    }
                    ("stall", None) => return Err(err("stall needs :MS")),
                    _ => return Err(err("unknown fault or unexpected :argument")),
                };
                Ok(Injection { at, fault })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_parse_and_bad_items_are_named() {
        let l = Injection::parse_list("corrupt@3, stall@10:50,vanish@99").unwrap();
        assert_eq!(l.len(), 3);
        assert_eq!(l[1].fault, Fault::Stall(50));
        let e = Injection::parse_list("corrupt@3,jam@4").unwrap_err();
        assert_eq!(e.item, "jam@4");
        assert!(Injection::parse_list("stall@4").is_err());
        assert!(Injection::parse_list("corrupt@0").is_err());
    }
}
