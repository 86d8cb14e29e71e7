//! What the kernel does with a UDP socket's receive side: the buffer it
//! grants and what it dropped when that buffer was full. A count over UDP
//! is exact only with both: the buffer sized for what may queue while the
//! reader is descheduled, and the drops read back rather than assumed 0.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

/// The local address to send to `peer` from: its family's loopback for a
/// loopback peer (nothing leaves the machine), else its family's any.
pub fn local_for(peer: SocketAddr) -> SocketAddr {
    let ip = match (peer.ip(), peer.ip().is_loopback()) {
        (IpAddr::V4(_), true) => IpAddr::V4(Ipv4Addr::LOCALHOST),
        (IpAddr::V4(_), false) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
        (IpAddr::V6(_), true) => IpAddr::V6(Ipv6Addr::LOCALHOST),
        (IpAddr::V6(_), false) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
    };
    SocketAddr::new(ip, 0)
}

/// Why `peer` cannot be one tracker's address, if it cannot: port 0, the
/// unspecified address, broadcast or multicast.
pub fn not_a_peer(peer: SocketAddr) -> Option<&'static str> {
    let ip = peer.ip();
    if peer.port() == 0 {
        Some("port 0 names no listener")
    } else if ip.is_unspecified() {
        Some("the unspecified address names no host")
    } else if ip.is_multicast() || matches!(ip, IpAddr::V4(v4) if v4.is_broadcast()) {
        Some("a broadcast or multicast address names no one tracker")
    } else {
        None
    }
}

/// The kernel's drop count for a UDP socket (/proc/net/udp, matched by the
/// socket's inode); `None` where that cannot be read.
pub fn kernel_drops(socket: &UdpSocket) -> Option<u64> {
    use std::os::fd::AsRawFd;
    let link = std::fs::read_link(format!("/proc/self/fd/{}", socket.as_raw_fd())).ok()?;
    let inode = link
        .to_str()?
        .strip_prefix("socket:[")?
        .strip_suffix(']')?
        .to_string();
    for table in ["/proc/net/udp", "/proc/net/udp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() >= 13 && f[9] == inode {
                return f[12].parse().ok();
            }
        }
    }
    None
}

/// SO_RCVBUF (the kernel doubles it and caps it at net.core.rmem_max).
pub fn set_recv_buffer(socket: &UdpSocket, bytes: usize) {
    use std::os::fd::AsRawFd;
    let v = bytes.min(i32::MAX as usize) as libc::c_int;
    // SAFETY: a valid socket fd and a c_int option value of the right size.
    unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &v as *const libc::c_int as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
}

/// The receive buffer the kernel granted (SO_RCVBUF read back), bytes.
pub fn recv_buffer(socket: &UdpSocket) -> Option<u64> {
    use std::os::fd::AsRawFd;
    let mut v: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: a valid socket fd, and an out value and length of the option's size.
    let rc = unsafe {
        libc::getsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &mut v as *mut libc::c_int as *mut libc::c_void,
            &mut len,
        )
    };
    (rc == 0).then_some(v as u64)
}
