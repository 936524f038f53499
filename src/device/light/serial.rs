//! [`SerialLightController`]: the light controller on a serial port (`serialport` crate).

use std::io::{self, Read, Write};
use std::time::Duration;

use firmware_protocol::{Identity, Levels, Reply, Request};

use super::client::{Client, ClientOptions, Link, LinkStats};
use super::{LightConfig, LightController, LightError, SegmentMap};

/// A serial port as the driver needs it. Implemented for `serialport`'s boxed ports and, on Unix,
/// its `TTYPort` (what `TTYPort::pair()` returns).
pub trait Port: Read + Write + Send {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
    /// Discards bytes received but not read (stale replies).
    fn discard_input(&mut self) -> io::Result<()>;
}

impl Port for Box<dyn serialport::SerialPort> {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.set_timeout(timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.clear(serialport::ClearBuffer::Input)
            .map_err(io::Error::from)
    }
}

#[cfg(unix)]
impl Port for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        serialport::SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        serialport::SerialPort::clear(self, serialport::ClearBuffer::Input).map_err(io::Error::from)
    }
}

/// A [`Port`] as a [`Link`].
pub struct SerialLink<P: Port> {
    port: P,
    name: String,
    timeout: Option<Duration>,
}

impl<P: Port> Link for SerialLink<P> {
    fn name(&self) -> &str {
        &self.name
    }

    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }

    fn recv(&mut self, buf: &mut [u8], wait: Duration) -> io::Result<usize> {
        // A zero timeout would make some backends block forever.
        let wait = wait.max(Duration::from_millis(1));
        if self.timeout != Some(wait) {
            self.port.set_read_timeout(wait)?;
            self.timeout = Some(wait);
        }
        match self.port.read(buf) {
            Ok(0) => Err(io::Error::new(io::ErrorKind::UnexpectedEof, "port closed")),
            Ok(n) => Ok(n),
            Err(e)
                if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock =>
            {
                Ok(0)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(e),
        }
    }
}

/// The light controller on a serial port.
pub struct SerialLightController<P: Port = Box<dyn serialport::SerialPort>> {
    client: Client<SerialLink<P>>,
    identity: Identity,
}

impl SerialLightController<Box<dyn serialport::SerialPort>> {
    /// Opens the port named in `config`, then identifies the device and checks its protocol version.
    pub fn open(config: &LightConfig) -> Result<Self, LightError> {
        let port = serialport::new(&config.port, config.baud)
            .timeout(config.timeout)
            .open()
            .map_err(|source| LightError::Open {
                port: config.port.clone(),
                source,
            })?;
        Self::new(port, &config.port, config)
    }
}

impl<P: Port> SerialLightController<P> {
    /// Drives an already open port: identifies the device and checks its protocol version and channels.
    pub fn new(mut port: P, name: &str, config: &LightConfig) -> Result<Self, LightError> {
        // Whatever a previous session left in the buffer is not ours.
        if let Err(e) = port.discard_input() {
            tracing::debug!(port = name, error = %e, "could not discard input");
        }
        let link = SerialLink {
            port,
            name: name.to_string(),
            timeout: None,
        };
        let mut client = Client::new(link, config.client_options(), config.segments);
        let identity = client.handshake()?;
        tracing::info!(
            port = name,
            model = identity.model(),
            firmware = ?identity.firmware,
            channels = identity.channels(),
            "LED controller identified"
        );
        Ok(SerialLightController { client, identity })
    }

    /// What the device said in the handshake.
    pub fn identity(&self) -> &Identity {
        &self.identity
    }

    /// What the host believes the channels are at (see [`Client::believed_levels`]).
    pub fn believed_levels(&self) -> Option<Levels> {
        self.client.believed_levels()
    }

    pub fn stats(&self) -> LinkStats {
        self.client.stats()
    }
}

impl<P: Port> LightController for SerialLightController<P> {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        self.client.transact(request)
    }
    fn segments(&self) -> SegmentMap {
        self.client.segments()
    }
}

impl LightConfig {
    pub(crate) fn client_options(&self) -> ClientOptions {
        ClientOptions {
            address: self.address,
            timeout: self.timeout,
            retries: self.retries,
            first_seq: self.first_seq,
        }
    }
}
