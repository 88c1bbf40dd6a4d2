//! occsim: a channel simulator for image-sensor visible light communication (optical camera
//! communication) between vehicles and roadside lights, after Yamazato et al., IEEE JSAC 2015.
//!
//! Data flows one way: job spec (JSON) -> validated spec -> model run -> statistics -> result.
//!
//! - [`spec`]: the wire format of every job kind and its validation into resolved types.
//! - [`physics`]: pure models: pinhole camera, vehicle motion, vibration, pixel illumination.
//! - [`stats`]: pure statistics: histograms on 0.1 px bins, moments, KL divergence, spectra.
//! - [`measure`]: pure readers of measured data (CSV flows and curves, frames) and measurement.
//! - [`audit`]: pure model audit: residual signatures, catalogued effects, model selection.
//! - [`jobs`]: what each job kind computes, on top of the pure modules.
//! - [`report`]: pure presentation: SVG figures, HTML job and index pages, sweep CSV.
//! - [`progress`]: the progress-and-cancel handle long computations report through.
//! - [`store`]: the service's SQLite store (jobs, results, datasets).
//! - [`http`]: the service's HTTP API, its OpenAPI document and offline docs page.
//! - [`service`], [`config`]: `occsim serve`: settings, start-up and orderly shutdown.

pub mod audit;
pub mod config;
pub mod http;
pub mod jobs;
pub mod measure;
pub mod physics;
pub mod progress;
pub mod report;
pub mod service;
pub mod spec;
pub mod stats;
pub mod store;
