"""``technomap serve``: the campaign service (FastAPI under uvicorn) with its job queue."""
from __future__ import annotations

import click


@click.command()
@click.option("--host", default=None, help="Address to bind [default: 127.0.0.1]; anything else needs a token.")
@click.option("--port", default=None, type=click.IntRange(0, 65535), help="TCP port [default: 8000].")
@click.option("--data", default=None, type=click.Path(file_okay=False), help="Data root: jobs.sqlite and jobs/<id>/ "
              "[default: ./technomap-data].")
@click.option("--scheduler", default=None, help="Dask scheduler tcp://HOST:8786 [default: an embedded LocalCluster].")
@click.option("--workers", "n_workers", default=None, type=click.IntRange(1, 64), help="Embedded LocalCluster workers.")
@click.option("--max-jobs", default=None, type=click.IntRange(1, 64), help="Jobs running at once [default: 2].")
@click.option("--tls-ca-file", default=None, type=click.Path(dir_okay=False), help="CA of the Dask cluster's TLS "
              "(with --tls-cert/--tls-key; the scheduler address is then tls://HOST:8786).")
@click.option("--tls-cert", default=None, type=click.Path(dir_okay=False), help="Client certificate for the scheduler.")
@click.option("--tls-key", default=None, type=click.Path(dir_okay=False), help="Client private key for the scheduler.")
def serve(host, port, data, scheduler, n_workers, max_jobs, tls_ca_file, tls_cert, tls_key):
    """Serve the HTTP API, the job queue and the dashboard at http://HOST:PORT/ (API docs at /docs).

    Every option also reads TECHNOMAP_<OPTION> from the environment (e.g. TECHNOMAP_DATA);
    the bearer token comes from TECHNOMAP_TOKEN or the file named by TECHNOMAP_TOKEN_FILE.
    Jobs left running by a killed service resume on the next start. The job records are
    SQLite under the data root (one replica; a second service on the same data root is
    refused) unless TECHNOMAP_DATABASE_URL names a PostgreSQL database (any number of replicas).
    """
    import uvicorn
    from pydantic import ValidationError

    from mission.campaign.spec import format_errors
    from mission.cluster import check_tls
    from mission.service.app import create_app
    from mission.service.jobs import check_job_database
    from mission.service.settings import Settings

    given = {"host": host, "port": port, "data": data, "scheduler": scheduler, "n_workers": n_workers,
             "max_jobs": max_jobs, "tls_ca_file": tls_ca_file, "tls_cert": tls_cert, "tls_key": tls_key}
    try:
        settings = Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        for line in format_errors(exc):
            click.echo(f"technomap serve: {line.removeprefix('<root>: ')}", err=True)
        raise click.exceptions.Exit(2)
    try:  # refuse here, in one line: bad TLS files, a second replica on one SQLite file, an unreachable database
        check_tls(settings.scheduler, settings.tls)
        check_job_database(settings)
    except (RuntimeError, ValueError) as exc:
        click.echo(f"technomap serve: {exc}", err=True)
        raise click.exceptions.Exit(2)
    click.echo(f"technomap service on http://{settings.host}:{settings.port}/ (data {settings.data_root}, "
               f"dask {settings.scheduler or 'embedded LocalCluster'}, token {'required' if settings.token else 'off'})",
               err=True)
    from mission.service.timeouts import header_timeout_protocol

    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info",
                timeout_graceful_shutdown=30, timeout_keep_alive=settings.keep_alive_seconds,
                http=header_timeout_protocol(settings.header_seconds))  # slow headers: closed (slowloris)
