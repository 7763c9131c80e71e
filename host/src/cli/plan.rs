//! `trackletmapper plan (--map MAP | --map-server MAP.yaml) --start x,y --goal x,y … --out DIR`:
//! routes on a map with the core's A* (the paper's planning experiment).

use std::path::PathBuf;

use anyhow::bail;

use super::common::{read_config, CommonArgs};

use trackletmapper::plan::map_server::PixelMeaning;
use trackletmapper::plan::route::{
    plan_routes, MapSource, PlanSettings, RouteRequest, RouteStatus,
};

const AFTER_HELP: &str = "\
Coordinates are map metres: the world frame of the recordings for a pipeline map, the
map_server frame for a YAML. Routes: `--start S --goal G1 --goal G2` plans S->G1 and
S->G2; each `--route x0,y0:x1,y1` adds one more route.

Example (a map built by `trackletmapper map`):
  trackletmapper plan --map out/map --start 126.8,36.7 --goal 31.7,59.8 --out out/plan
  trackletmapper plan --map-server other/map.yaml --route 1.0,2.0:8.5,3.0 --out out/plan2

Costs: a pipeline map's classes take the paper's class costs (Obstacle 254 lethal, Road 150,
Pedestrian 5, Crossing 10, unobserved/unknown 200: expensive but passable), then Gaussian
smoothing (sigma 1 cell). A map_server map is read with nav2's rules (map_server + the
costmap static layer); its unknown cells cost 200. Cells of cost >= 253 are impassable.
Override with --config (TOML: base, [costmap], [map_server]; docs/FORMAT.md \"Plan
outputs\") or the flags above.

Writes OUT/routes.json (cells, poses, length, cost, expansions, status per route),
OUT/routes.png (routes in magenta, starts white, goals cyan) and OUT/costmap.pgm/.yaml (the
costs planned on). A start or goal outside the map or in an obstacle is an error; a goal
that cannot be reached is reported (status no_path) and the command exits non-zero.";

/// Plan routes on a map and write routes.json, routes.png and the costmap used.
#[derive(Debug, clap::Args)]
#[command(after_help = AFTER_HELP)]
pub struct PlanArgs {
    /// A map directory written by `trackletmapper map`.
    #[arg(
        long,
        conflicts_with = "map_server",
        required_unless_present = "map_server"
    )]
    pub map: Option<PathBuf>,
    /// A ROS map_server map: the YAML (image PGM or PNG; modes trinary, scale, raw).
    #[arg(long, value_name = "YAML")]
    pub map_server: Option<PathBuf>,
    /// Start of the routes given with --goal, "x,y" in metres.
    #[arg(
        long,
        value_name = "X,Y",
        allow_hyphen_values = true,
        requires = "goal"
    )]
    pub start: Option<String>,
    /// A goal "x,y" in metres; repeat for several routes from --start.
    #[arg(
        long,
        value_name = "X,Y",
        allow_hyphen_values = true,
        requires = "start"
    )]
    pub goal: Vec<String>,
    /// One more route "x0,y0:x1,y1" (start:goal, metres); repeatable.
    #[arg(long, value_name = "X0,Y0:X1,Y1", allow_hyphen_values = true)]
    pub route: Vec<String>,
    /// Output directory (routes.json, routes.png, costmap.pgm/.yaml).
    #[arg(long)]
    pub out: PathBuf,
    /// Settings as TOML: base, [costmap] (as `map --config`), [map_server].
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Class costs "obstacle,road,pedestrian,crossing" (nav2 costs, ≤ 254).
    #[arg(long, value_name = "O,R,P,C")]
    pub class_costs: Option<String>,
    /// Cost of unobserved / unknown cells (≤ 252; both map sources).
    #[arg(long)]
    pub unknown_cost: Option<u8>,
    /// Gaussian smoothing σ in cells (0 = none; both map sources).
    #[arg(long)]
    pub smooth_sigma: Option<f32>,
    /// Price of distance added to every cell cost (the core's base, default 30).
    #[arg(long)]
    pub base: Option<u32>,
    /// How to read map_server pixels: auto (TrackletMapper's own raw exports as costs,
    /// everything else by nav2's occupancy rules), occupancy, costs.
    #[arg(long, value_name = "auto|occupancy|costs")]
    pub pixels: Option<String>,
    #[command(flatten)]
    pub common: CommonArgs,
}

fn point(s: &str, what: &str) -> anyhow::Result<(f64, f64)> {
    let parsed = s
        .split_once(',')
        .and_then(|(x, y)| Some((x.trim().parse::<f64>().ok()?, y.trim().parse::<f64>().ok()?)));
    match parsed {
        Some((x, y)) if x.is_finite() && y.is_finite() => Ok((x, y)),
        _ => bail!("{what}: expected \"x,y\" in metres, found {s:?}"),
    }
}

fn settings(args: &PlanArgs) -> anyhow::Result<PlanSettings> {
    let mut s: PlanSettings = read_config(args.config.as_deref())?;
    if let Some(c) = &args.class_costs {
        let v: Vec<u8> = c
            .split(',')
            .map(|t| t.trim().parse::<u8>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                anyhow::anyhow!("--class-costs: expected 4 numbers 0..=254, found {c:?}")
            })?;
        s.costmap.class_costs = v
            .try_into()
            .map_err(|_| anyhow::anyhow!("--class-costs: expected 4 numbers, found {c:?}"))?;
    }
    if let Some(u) = args.unknown_cost {
        s.costmap.unknown_cost = u;
        s.map_server.unknown_cost = u;
    }
    if let Some(sigma) = args.smooth_sigma {
        s.costmap.smooth_sigma_cells = sigma;
        s.map_server.smooth_sigma_cells = sigma;
    }
    if let Some(b) = args.base {
        s.base = b;
    }
    if let Some(p) = &args.pixels {
        s.map_server.pixels = match p.as_str() {
            "auto" => PixelMeaning::Auto,
            "occupancy" => PixelMeaning::Occupancy,
            "costs" => PixelMeaning::Costs,
            _ => bail!("--pixels: expected auto, occupancy or costs, found {p:?}"),
        };
    }
    Ok(s)
}

pub fn run(args: PlanArgs) -> anyhow::Result<()> {
    let source = match (&args.map, &args.map_server) {
        (Some(m), None) => MapSource::Pipeline(m.clone()),
        (None, Some(y)) => MapSource::MapServer(y.clone()),
        _ => bail!("give exactly one of --map MAPDIR or --map-server MAP.yaml"),
    };
    let mut requests = Vec::new();
    if let Some(s) = &args.start {
        let start = point(s, "--start")?;
        for g in &args.goal {
            requests.push(RouteRequest {
                start,
                goal: point(g, "--goal")?,
            });
        }
    }
    for r in &args.route {
        let Some((a, b)) = r.split_once(':') else {
            bail!("--route: expected \"x0,y0:x1,y1\", found {r:?}");
        };
        requests.push(RouteRequest {
            start: point(a, "--route start")?,
            goal: point(b, "--route goal")?,
        });
    }
    let cfg = settings(&args)?;
    let report = plan_routes(&source, &requests, &cfg, &args.out)?;
    let mut failed = 0;
    for (i, r) in report.routes.iter().enumerate() {
        match r.status {
            RouteStatus::Ok => println!(
                "route {}: ({:.2}, {:.2}) -> ({:.2}, {:.2}): {:.1} m, {} cells, cost {}, {} expansions, {:.1} ms",
                i + 1,
                r.start[0],
                r.start[1],
                r.goal[0],
                r.goal[1],
                r.length_m,
                r.cells.len(),
                r.cost,
                r.expansions,
                r.seconds * 1e3
            ),
            _ => {
                failed += 1;
                println!(
                    "route {}: ({:.2}, {:.2}) -> ({:.2}, {:.2}): {:?}: {}",
                    i + 1,
                    r.start[0],
                    r.start[1],
                    r.goal[0],
                    r.goal[1],
                    r.status,
                    r.message.as_deref().unwrap_or("")
                );
            }
        }
    }
    println!(
        "{} routes on a {} × {} map -> {}",
        report.routes.len(),
        report.map.width,
        report.map.height,
        args.out.display()
    );
    if failed > 0 {
        bail!("{failed} of {} routes found no path", report.routes.len());
    }
    Ok(())
}
