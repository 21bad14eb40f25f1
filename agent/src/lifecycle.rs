//! How an agent process learns that it should stop, besides signals.

/// Completes when standard input reaches its end (or fails). A launcher that gives its agent
/// a pipe as stdin and holds the other end makes the agent stop when the launcher ends,
/// however it ends (even by SIGKILL, when no handler runs): the kernel closes the pipe.
pub async fn stdin_closed() {
    use tokio::io::AsyncReadExt;
    let mut stdin = tokio::io::stdin();
    let mut buf = [0u8; 256];
    while let Ok(n) = stdin.read(&mut buf).await {
        if n == 0 {
            return;
        }
    }
}
