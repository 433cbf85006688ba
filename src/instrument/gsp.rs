//! GSP-SIM (and any GSP ASCII instrument) as an [`Instrument`]: its driver, one call per step.

use std::time::Duration;

use super::{Instrument, InstrumentError, Reading, SpectrumUnit};
use crate::driver::Driver;
use crate::protocol::Warning;
use crate::protocol::command::{HolderSlot, Pose, Scan};
use crate::transport::Transport;

fn reading(s: Scan) -> Reading {
    Reading {
        int_ms: s.int_ms,
        avg: s.avg,
        range: s.range,
        temp_c: s.temp_c,
        saturated: s.saturated,
        values: s.counts.iter().map(|&c| f64::from(c)).collect(),
        warmup: s.warning == Some(Warning::WW),
        dark_stale: s.warning == Some(Warning::WD),
        unit: SpectrumUnit::Counts,
    }
}

impl<T: Transport> Instrument for Driver<T> {
    async fn home(&mut self) -> Result<(), InstrumentError> {
        Ok(Driver::home(self).await?)
    }

    async fn move_to(&mut self, pose: Pose) -> Result<(), InstrumentError> {
        Ok(Driver::move_to(self, pose).await?)
    }

    async fn positions(&mut self) -> Result<Pose, InstrumentError> {
        Ok(Driver::positions(self).await?)
    }

    async fn lamp_on(&mut self) -> Result<(), InstrumentError> {
        Ok(self.lamp(true).await?)
    }

    async fn wait_lamp_ready_or(
        &mut self,
        limit: Duration,
        each: impl FnMut(f64),
        stop: impl Fn() -> bool,
    ) -> Result<bool, InstrumentError> {
        Ok(Driver::wait_lamp_ready_or(self, limit, each, stop).await?)
    }

    async fn set_exposure(&mut self, int_ms: u32, avg: u32, range: u8) -> Result<(), InstrumentError> {
        Ok(Driver::set_exposure(self, int_ms, avg, range).await?)
    }

    async fn scan(&mut self, nominal: Duration) -> Result<Reading, InstrumentError> {
        Ok(reading(Driver::scan(self, nominal).await?))
    }

    async fn scan_then_start_move(
        &mut self,
        nominal: Duration,
        next: Pose,
    ) -> Result<(Reading, bool), InstrumentError> {
        let (s, moving) = Driver::scan_then_start_move(self, nominal, next).await?;
        Ok((reading(s), moving))
    }

    async fn finish_move(&mut self) -> Result<(), InstrumentError> {
        Ok(self.wait_started_move().await?)
    }

    async fn dark(&mut self, nominal: Duration) -> Result<Option<Reading>, InstrumentError> {
        self.shutter(false).await?;
        let s = Driver::scan(self, nominal).await;
        // The shutter opens again whatever the scan did.
        self.shutter(true).await?;
        Ok(Some(reading(s?)))
    }

    fn spectrum_unit(&self) -> SpectrumUnit {
        SpectrumUnit::Counts
    }

    async fn holder(&mut self, slot: HolderSlot) -> Result<(), InstrumentError> {
        Ok(Driver::holder(self, slot).await?)
    }
}
