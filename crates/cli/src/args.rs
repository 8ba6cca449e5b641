//! Options and value parsers shared by several commands: one definition per concept, so that the
//! same flag means the same thing with the same default everywhere.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, ToSocketAddrs};
use std::path::PathBuf;
use truepose_ik::Branch;

/// The bus domain.
#[derive(clap::Args, Debug, Clone)]
pub struct BusOptions {
    /// Bus domain: processes of one cell share it; different domains never see each other.
    #[arg(long, default_value = "truepose")]
    pub domain: String,
}

/// The virtual cell's truth.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TruthOptions {
    /// Virtual-cell file (the simulated truth: errors, compliance, tracker; config/cells/virtual.toml
    /// is the embedded default).
    #[arg(long, value_name = "FILE")]
    pub truth: Option<PathBuf>,
    /// Preset of the virtual cell: ideal (the kind cell: white tracker noise, no backlash, no
    /// dynamics), optical-cmm (the default: a laser tracker or optical CMM), mocap (a
    /// motion-capture system), paper (the source paper's setting); a --truth file's own presets.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
}

impl TruthOptions {
    /// The virtual cell.
    pub fn load(&self) -> anyhow::Result<truepose_sim::VirtualCellSpec> {
        crate::inputs::load_truth(self.truth.as_deref(), self.preset.as_deref())
    }

    /// The same options for a child process (`--truth FILE --preset NAME`, as given).
    pub fn forward(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(p) = &self.truth {
            v.extend(["--truth".to_owned(), p.display().to_string()]);
        }
        if let Some(p) = &self.preset {
            v.extend(["--preset".to_owned(), p.clone()]);
        }
        v
    }
}

/// `--branch shoulder,elbow,wrist`.
/// A simulated tracker's sample rate (Hz): 0 < rate ≤ 1000.
pub fn rate_hz(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("`{s}`: a sample rate in Hz, 0 < rate ≤ 1000")),
    }
}

pub fn branch(s: &str) -> Result<Branch, String> {
    Branch::parse(s).ok_or_else(|| format!("`{s}`: expected shoulder,elbow,wrist as left|right,up|down,noflip|flip"))
}

/// Six comma-separated joint values (deg).
pub fn joints_deg(s: &str) -> Result<[f64; 6], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| "six numbers, comma-separated".to_owned())?;
    let a: [f64; 6] = v.try_into().map_err(|_| "six numbers, comma-separated".to_owned())?;
    if a.iter().any(|x| !(x.abs() <= 360.0)) {
        return Err("joint values within ±360°".into());
    }
    Ok(a)
}

/// A UR controller version: 3.x is a CB3, 5.x an e-Series; `MAJOR.MINOR.BUGFIX[.BUILD]`.
pub fn ur_version(s: &str) -> Result<[u32; 4], String> {
    let err = || format!("`{s}`: a CB3 (3.x) or an e-Series (5.x), MAJOR.MINOR.BUGFIX[.BUILD]");
    let v: Vec<u32> = s.split('.').map(|x| x.parse::<u32>()).collect::<Result<_, _>>().map_err(|_| err())?;
    if !(v.len() == 3 || v.len() == 4) || !(v[0] == 3 || v[0] == 5) {
        return Err(err());
    }
    Ok([v[0], v[1], v[2], v.get(3).copied().unwrap_or(0)])
}

/// A NatNet stream version `MAJOR.MINOR[.BUGFIX]`, 3.x or 4.x.
pub fn natnet_version(s: &str) -> Result<[u8; 4], String> {
    let err = || format!("`{s}`: expected MAJOR.MINOR, 3.x or 4.x");
    let v: Vec<u8> = s.split('.').map(|x| x.parse::<u8>()).collect::<Result<_, _>>().map_err(|_| err())?;
    if v.len() < 2 || v.len() > 3 || !(v[0] == 3 || v[0] == 4) {
        return Err(err());
    }
    Ok([v[0], v[1], v.get(2).copied().unwrap_or(0), 0])
}

/// `HOST[:PORT]` with the NatNet command port (1510) as the default.
pub fn natnet_addr(s: &str) -> Result<SocketAddr, String> {
    host_port(s, 1510)
}

/// `HOST[:PORT]` resolved to one address.
pub fn host_port(s: &str, default_port: u16) -> Result<SocketAddr, String> {
    let with_port = if s.rsplit_once(':').is_some_and(|(_, p)| p.parse::<u16>().is_ok()) {
        s.to_owned()
    } else {
        format!("{s}:{default_port}")
    };
    with_port.to_socket_addrs().map_err(|e| format!("`{s}`: {e}"))?.next().ok_or_else(|| format!("`{s}`: no address"))
}

/// `GROUP:PORT` of a multicast group.
pub fn multicast_group(s: &str) -> Result<SocketAddrV4, String> {
    let a: SocketAddrV4 = s.parse().map_err(|_| format!("`{s}`: expected GROUP:PORT"))?;
    if !a.ip().is_multicast() {
        return Err(format!("`{s}`: {} is not a multicast group", a.ip()));
    }
    Ok(a)
}

/// `ur://HOST[:RTDE_PORT]`.
pub fn ur_address(s: &str) -> Result<truepose_controller::UrAddress, String> {
    truepose_controller::UrAddress::parse(s).map_err(|e| e.to_string())
}

/// Multicast group and interface as the NatNet crate takes them.
pub fn multicast(group: Option<SocketAddrV4>, iface: Ipv4Addr) -> Option<(Ipv4Addr, u16, Ipv4Addr)> {
    group.map(|g| (*g.ip(), g.port(), iface))
}

/// Pins the process to `cpu` (the simulators, to keep a CPU for the controller).
pub fn pin(cpu: Option<usize>) -> anyhow::Result<()> {
    if let Some(c) = cpu {
        truepose_controller::pin_to_cpu(c).map_err(|e| anyhow::anyhow!("--cpu {c}: {e}"))?;
    }
    Ok(())
}

/// A path tolerance (mm): 0.0001 … 10000.
pub fn path_tol_mm(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (1e-4..=1e4).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: a tolerance in mm, 0.0001 … 10000")),
    }
}

/// The virtual robot's start joints (deg): `virtual-robot --start-deg` and `execute-script
/// --start-deg` default to these.
pub const START_DEG: [f64; 6] = [11.46, -74.48, 85.94, -103.13, -89.95, 0.0];
/// [`START_DEG`] as the flags' default text.
pub const START_DEG_TEXT: &str = "11.46,-74.48,85.94,-103.13,-89.95,0";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsers_accept_and_refuse() {
        assert_eq!(ur_version("5.11.1.108318"), Ok([5, 11, 1, 108318]));
        assert_eq!(ur_version("3.15.7"), Ok([3, 15, 7, 0]));
        assert!(ur_version("4.1.0").is_err() && ur_version("5.11").is_err() && ur_version("x").is_err());
        assert_eq!(natnet_version("4.1"), Ok([4, 1, 0, 0]));
        assert!(natnet_version("2.10").is_err() && natnet_version("4").is_err());
        assert!(joints_deg("1,2,3,4,5,6").is_ok());
        assert!(joints_deg("1,2,3").is_err() && joints_deg("1,2,3,4,5,NaN").is_err());
        assert!(multicast_group("239.255.42.99:1511").is_ok() && multicast_group("127.0.0.1:1511").is_err());
        assert_eq!(natnet_addr("127.0.0.1").map(|a| a.port()), Ok(1510));
        assert!(branch("right,up,noflip").is_ok() && branch("up").is_err());
    }

    #[test]
    fn the_start_joints_text_is_the_start_joints() {
        assert_eq!(joints_deg(START_DEG_TEXT), Ok(START_DEG));
    }
}
