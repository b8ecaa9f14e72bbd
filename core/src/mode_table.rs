//! Per-mode data as one table indexed by [`Mode`], not as a field per mode: a mode added to the
//! vocabulary gets its slot by being in `Mode::ALL`, and code reads `table[mode]` instead of
//! naming the modes in an `if HacLac else` (issue #18). A mode without such data holds the
//! table's "none" (`None`, `false`).

use crate::Mode;
use core::ops::{Index, IndexMut};
use serde::{Deserialize, Serialize};

/// One `T` per control mode, in `Mode::ALL`'s order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModeTable<T>([T; Mode::COUNT]);

impl<T> ModeTable<T> {
    /// The table of `f(mode)` for every mode.
    pub fn from_fn(mut f: impl FnMut(Mode) -> T) -> Self {
        ModeTable(Mode::ALL.map(&mut f))
    }

    /// Every mode with its entry, in `Mode::ALL`'s order.
    pub fn iter(&self) -> impl Iterator<Item = (Mode, &T)> {
        Mode::ALL.into_iter().zip(self.0.iter())
    }

    /// The table of `f(mode, entry)`.
    pub fn map<U>(self, mut f: impl FnMut(Mode, T) -> U) -> ModeTable<U> {
        let mut modes = Mode::ALL.into_iter();
        ModeTable(
            self.0
                .map(|t| f(modes.next().expect("one mode per entry"), t)),
        )
    }

    /// The table of `f(mode, entry)`, or the first mode's error (in `Mode::ALL`'s order).
    pub fn try_map<U, E>(
        self,
        mut f: impl FnMut(Mode, T) -> Result<U, E>,
    ) -> Result<ModeTable<U>, E> {
        let mut first_error = None;
        let mapped = self.map(|m, t| match f(m, t) {
            Ok(u) => Some(u),
            Err(e) => {
                first_error.get_or_insert(e);
                None
            }
        });
        match first_error {
            Some(e) => Err(e),
            None => Ok(mapped.map(|_, u| u.expect("no error, so every entry mapped"))),
        }
    }
}

impl<T> ModeTable<Option<T>> {
    /// The table with `value` for `modes` and `None` for the others.
    pub fn with(entries: impl IntoIterator<Item = (Mode, T)>) -> Self {
        let mut table = ModeTable::from_fn(|_| None);
        for (m, v) in entries {
            table[m] = Some(v);
        }
        table
    }

    /// The modes that have an entry.
    pub fn modes(&self) -> impl Iterator<Item = Mode> + '_ {
        self.iter().filter(|(_, v)| v.is_some()).map(|(m, _)| m)
    }
}

impl<T: Default> Default for ModeTable<T> {
    /// Every mode's entry the default (`None`, `false`).
    fn default() -> Self {
        ModeTable::from_fn(|_| T::default())
    }
}

impl<T> Index<Mode> for ModeTable<T> {
    type Output = T;

    #[inline(always)]
    fn index(&self, m: Mode) -> &T {
        &self.0[m.index()]
    }
}

impl<T> IndexMut<Mode> for ModeTable<T> {
    #[inline(always)]
    fn index_mut(&mut self, m: Mode) -> &mut T {
        &mut self.0[m.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_mode_reads_its_own_entry() {
        let t = ModeTable::from_fn(|m| m.code());
        for m in Mode::ALL {
            assert_eq!(t[m], m.code());
        }
        let with = ModeTable::with([(Mode::Rst, 7), (Mode::Ppf, 3)]);
        assert_eq!(with[Mode::Rst], Some(7));
        assert_eq!(with[Mode::Ppf], Some(3));
        assert_eq!(with[Mode::HacLac], None);
        let mut modes = with.modes();
        assert_eq!(
            (modes.next(), modes.next(), modes.next()),
            (Some(Mode::Ppf), Some(Mode::Rst), None)
        );
    }

    #[test]
    fn try_map_reports_the_first_error_in_mode_order() {
        let t = ModeTable::from_fn(|m| m);
        let r: Result<ModeTable<u8>, Mode> = t.try_map(|m, _| {
            if m.has_integral_action() {
                Err(m)
            } else {
                Ok(m.code())
            }
        });
        assert_eq!(r, Err(Mode::HacLac));
        let ok: Result<ModeTable<u8>, ()> = t.try_map(|m, _| Ok(m.code() * 2));
        assert_eq!(ok.unwrap()[Mode::Rst], 8);
    }
}
