//! Serial port transport (tokio-serial); the only module that names the serial crates.

use tokio_serial::{DataBits, FlowControl, Parity, SerialPort, SerialPortBuilderExt, SerialStream, StopBits};

use super::TransportError;

/// The protocol's default line speed.
pub const DEFAULT_BAUD: u32 = 38_400;

/// Opens `path` at `baud`, 8N1, no flow control, with DTR and RTS raised
/// (some adapters power the instrument's interface from them).
pub fn open(path: &str, baud: u32) -> Result<SerialStream, TransportError> {
    let err = |source| TransportError::Serial {
        path: path.to_string(),
        baud,
        source,
    };
    let mut port = tokio_serial::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .open_native_async()
        .map_err(err)?;
    // A pseudo-terminal has no modem lines; raising them there fails harmlessly.
    let _ = port.write_data_terminal_ready(true);
    let _ = port.write_request_to_send(true);
    Ok(port)
}

/// One serial port found on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// Device path.
    pub path: String,
    /// Kind and, for USB adapters, vendor/product.
    pub description: String,
}

/// Lists the serial ports the operating system reports.
pub fn list() -> Result<Vec<PortInfo>, TransportError> {
    let ports = tokio_serial::available_ports().map_err(TransportError::Enumerate)?;
    Ok(ports
        .into_iter()
        .map(|p| {
            let description = match p.port_type {
                tokio_serial::SerialPortType::UsbPort(u) => format!(
                    "USB {:04x}:{:04x} {} {}",
                    u.vid,
                    u.pid,
                    u.manufacturer.unwrap_or_default(),
                    u.product.unwrap_or_default()
                )
                .trim_end()
                .to_string(),
                tokio_serial::SerialPortType::PciPort => "PCI".into(),
                tokio_serial::SerialPortType::BluetoothPort => "Bluetooth".into(),
                tokio_serial::SerialPortType::Unknown => "unknown".into(),
            };
            PortInfo {
                path: p.port_name,
                description,
            }
        })
        .collect())
}
