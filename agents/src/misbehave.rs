//! A deliberately wrong agent, for `encircle conform plant` (docs/PROTOCOL.md §6): the real
//! controller's answers, sent wrongly over a window of sim time, so that a bench's plant meets
//! a flood or an invalid command at the same ticks in every run (lockstep answers them all).
//! Never used by a run of its own; `encircle agent --misbehave` is hidden.

use encircle_runtime::accept::FLOOD_PER_TICK;
use encircle_runtime::msg::Setpoint;

/// How the agent misbehaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MisbehaveKind {
    /// Every answer is sent [`FLOOD_COPIES`] times (`seq` rising): the first
    /// [`FLOOD_PER_TICK`] carry the controller's command, the rest [`FLOOD_COMMAND`], which a
    /// plant that takes more than its allowance flies.
    Flood,
    /// Every answer's command is NaN on even ticks and twice `plant.max_command` on odd ones.
    Invalid,
}

/// Copies of one answer a flooding agent sends.
pub const FLOOD_COPIES: u32 = FLOOD_PER_TICK + 4;
/// The command of the copies past the allowance.
pub const FLOOD_COMMAND: [f64; 2] = [0.0, 0.0];

/// A misbehaviour over [from, until) of sim time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Misbehave {
    pub kind: MisbehaveKind,
    pub from_ns: u64,
    pub until_ns: u64,
    /// `plant.max_command`.
    pub max_command: f64,
    /// The plant period, ns.
    pub tick_ns: u64,
}

impl Misbehave {
    fn on(&self, sp: &Setpoint) -> bool {
        let t = sp.tick.saturating_mul(self.tick_ns);
        (self.from_ns..self.until_ns).contains(&t) && !sp.is_skip()
    }

    /// The batch to send in place of `batch` (a copy of it when it is not touched).
    pub fn apply(&self, batch: &[Setpoint], out: &mut Vec<Setpoint>) {
        out.clear();
        for sp in batch {
            if !self.on(sp) {
                out.push(*sp);
                continue;
            }
            match self.kind {
                MisbehaveKind::Invalid => {
                    let mut bad = *sp;
                    bad.cmd = if sp.tick % 2 == 0 {
                        [f64::NAN, sp.cmd[1]]
                    } else {
                        [2.0 * self.max_command, sp.cmd[1]]
                    };
                    out.push(bad);
                }
                MisbehaveKind::Flood => out.push(*sp),
            }
        }
    }

    /// Appends to `out` what follows `batch` in its sample (a flood's copies).
    pub fn extra(&self, batch: &[Setpoint], out: &mut Vec<Setpoint>) {
        if self.kind != MisbehaveKind::Flood {
            return;
        }
        for sp in batch.iter().filter(|sp| self.on(sp)) {
            for j in 1..FLOOD_COPIES {
                let mut copy = *sp;
                copy.seq = sp.seq + u64::from(j);
                if j >= FLOOD_PER_TICK {
                    copy.cmd = FLOOD_COMMAND;
                }
                out.push(copy);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(kind: MisbehaveKind) -> Misbehave {
        Misbehave {
            kind,
            from_ns: 500_000_000,
            until_ns: 1_500_000_000,
            max_command: 50.0,
            tick_ns: 10_000_000,
        }
    }

    fn sp(tick: u64) -> Setpoint {
        Setpoint {
            tick,
            seq: 7,
            cmd: [1.0, 2.0],
            ..Default::default()
        }
    }

    #[test]
    fn a_flood_sends_copies_past_the_allowance_with_another_command_in_its_window_only() {
        let (f, mut out) = (m(MisbehaveKind::Flood), Vec::new());
        f.extra(&[sp(49)], &mut out);
        assert!(out.is_empty(), "before the window");
        // The answer first, its copies after it, in one sample.
        f.apply(&[sp(50)], &mut out);
        f.extra(&[sp(50)], &mut out);
        assert_eq!(out.len() as u32, FLOOD_COPIES);
        assert_eq!((out[0].seq, out[1].seq), (7, 8));
        assert_eq!(out[FLOOD_PER_TICK as usize - 1].cmd, [1.0, 2.0]);
        assert_eq!(out[FLOOD_PER_TICK as usize].cmd, FLOOD_COMMAND);
        out.clear();
        f.extra(&[sp(150)], &mut out);
        assert!(out.is_empty(), "after the window");
    }

    #[test]
    fn an_invalid_agent_sends_nan_and_too_large_commands_in_its_window() {
        let (f, mut out) = (m(MisbehaveKind::Invalid), Vec::new());
        f.apply(&[sp(50), sp(51), sp(10)], &mut out);
        assert!(out[0].cmd[0].is_nan());
        assert_eq!(out[1].cmd, [100.0, 2.0]);
        assert_eq!(out[2].cmd, [1.0, 2.0]);
    }
}
