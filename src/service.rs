//! `occsim serve`: opens the store, starts the workers and the HTTP server, and shuts both
//! down in order on SIGTERM or Ctrl-C.

use std::future::Future;
use std::sync::Arc;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tracing::info;

use crate::config::Config;
use crate::http::{app, AppState};
use crate::jobs::queue::{Phase, Queue};
use crate::store::Store;

/// Binds `config.addr` and serves until SIGTERM or Ctrl-C.
pub async fn run(config: Config) -> anyhow::Result<()> {
    let listener = TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("cannot listen on {}", config.addr))?;
    serve(listener, config, shutdown_signal()).await
}

/// Serves on `listener` until `shutdown` completes. Then: stop accepting, let running jobs
/// finish within the grace period, put the rest back in the queue, return.
pub async fn serve(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(&config.data_dir).with_context(|| {
        format!(
            "cannot create the data directory {}",
            config.data_dir.display()
        )
    })?;
    let store = Store::open(&config.db).await?;
    let ours = crate::http::datasets::claim_data_dir(&store, &config.data_dir, &config.db).await?;
    let orphans = if ours {
        crate::http::datasets::remove_orphan_uploads(&store, &config.data_dir).await?
    } else {
        0
    };
    if orphans > 0 {
        info!(
            orphans,
            "removed upload directories no dataset names (an interrupted upload)"
        );
    }
    let config = Arc::new(config);
    let queue = Queue::new(store, config.clone())?;
    let (phase_tx, phase_rx) = watch::channel(Phase::Running);
    let phase_tx = Arc::new(phase_tx);
    let mut workers = {
        let queue = queue.clone();
        tokio::spawn(async move { queue.run_workers(phase_rx).await })
    };
    let drain = {
        let phase_tx = phase_tx.clone();
        async move {
            shutdown.await;
            info!("shutting down: no new requests or claims; running jobs may finish");
            phase_tx.send_replace(Phase::Draining);
        }
    };
    info!(addr = %listener.local_addr()?, workers = config.workers, db = %config.db.display(), "listening");
    let served = axum::serve(listener, app(AppState { queue }))
        .with_graceful_shutdown(drain)
        .await;
    // Also reached when the server failed: the workers must stop either way.
    phase_tx.send_replace(Phase::Draining);
    tokio::select! {
        _ = &mut workers => {}
        _ = tokio::time::sleep(config.shutdown_grace) => {
            info!("grace period over: re-queueing the jobs still running");
            phase_tx.send_replace(Phase::Stop);
            let _ = workers.await;
        }
    }
    info!("stopped");
    served.context("the HTTP server failed")
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
