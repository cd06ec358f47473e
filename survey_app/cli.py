"""`sculpt survey build|serve|export|status|withdraw`: a thin layer over survey_app's bundle and storage."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from pipeline.common.errors import InputError

APP = Path(__file__).with_name("app.py")


def register(sub: argparse._SubParsersAction) -> None:
    """Add `survey` and its subcommands to the `sculpt` parser."""
    p = sub.add_parser("survey", help="the human survey: build an item bundle, serve it to raters, export ratings",
                       description="The human survey of the paper: raters score each shape on two 1..5 questions.")
    s = p.add_subparsers(dest="survey_command", metavar="SUBCOMMAND")
    s.required = True

    b = s.add_parser("build", help="make an item bundle from trial directories")
    b.add_argument("trials", nargs="+", metavar="TRIAL", help="trial directories (each with final/view_<camera>_512.png)")
    b.add_argument("--out", required=True, help="bundle folder to create (must not exist or be empty)")
    b.add_argument("--camera", default="iso", help="which final view raters see (default iso)")
    b.add_argument("--px", type=int, default=512, help="size of that view in pixels (default 512)")
    b.add_argument("--seed", type=int, default=0, help="seeds item ids, attention checks and rater orders (default 0)")
    b.add_argument("--attention-checks", type=int, default=0, metavar="K",
                   help="add K attention-check items asking for a given rating (default 0)")
    b.add_argument("--platform", default="none", metavar="{prolific,mturk,none}",
                   help="where raters come from: prolific (PROLIFIC_PID in the link), mturk (workerId), "
                        "or none (a random code per rater; default)")
    b.add_argument("--completion-code", metavar="CODE",
                   help="the code the end page shows (required with --platform prolific or mturk)")
    b.add_argument("--completion-url", metavar="URL",
                   help="where the end page sends raters (default for prolific: "
                        "https://app.prolific.com/submissions/complete?cc=CODE; "
                        "mturk: none, the worker enters the code)")
    b.add_argument("--failed-check-code", metavar="CODE",
                   help="the code for a rater who failed an attention check (default: the completion code)")
    b.add_argument("--items-per-rater", type=int, metavar="K",
                   help="K shape items per rater, each item rated by a near-equal number of raters "
                        "(default: every item); attention checks come on top")
    b.add_argument("--assignment-timeout", type=float, default=3600.0, metavar="SECONDS",
                   help="release the unanswered items of a rater idle this long (default 3600)")
    b.set_defaults(func=cmd_build)

    v = s.add_parser("serve", help="serve a bundle to raters with Streamlit")
    v.add_argument("bundle", metavar="BUNDLE", help="bundle folder made by `sculpt survey build`")
    v.add_argument("--db", required=True, help="database URL, e.g. sqlite:///survey.sqlite or postgresql://...")
    v.add_argument("--address", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    v.add_argument("--port", type=int, default=8501, help="port (default 8501)")
    v.set_defaults(func=cmd_serve)

    e = s.add_parser("export", help="write the ratings table (CSV) from a survey database")
    e.add_argument("--db", required=True, help="database URL")
    e.add_argument("--out", required=True, help="CSV file to write (a <out>.meta.json is written beside it)")
    e.add_argument("--drop-attention", action="store_true", help="leave out the attention-check rows")
    e.add_argument("--drop-failed-raters", action="store_true",
                   help="leave out every rater who failed an attention check")
    e.set_defaults(func=cmd_export)

    t = s.add_parser("status", help="progress per rater (and per item) in the terminal")
    t.add_argument("--db", required=True, help="database URL")
    t.add_argument("--items", action="store_true", help="also show progress per item")
    t.set_defaults(func=cmd_status)

    w = s.add_parser("withdraw", help="remove a rater's answers on request (recorded in the withdrawals table)")
    w.add_argument("--db", required=True, help="database URL")
    w.add_argument("--rater", required=True, metavar="ID", help="the rater id (a crowd platform's participant id)")
    w.add_argument("--reason", default="requested by the rater", metavar="TEXT",
                   help="why, kept in the withdrawals table (default 'requested by the rater')")
    w.set_defaults(func=cmd_withdraw)


def cmd_build(args: argparse.Namespace) -> int:
    from .bundle import BuildConfig, build_bundle

    cfg = BuildConfig(camera=args.camera, px=args.px, seed=args.seed, attention_checks=args.attention_checks,
                      platform=args.platform, completion_code=args.completion_code,
                      completion_url=args.completion_url, failed_check_code=args.failed_check_code,
                      items_per_rater=args.items_per_rater, assignment_timeout_s=args.assignment_timeout)
    bundle = build_bundle(args.trials, args.out, cfg, command=["sculpt", *sys.argv[1:]])
    n_att = sum(1 for it in bundle.items if it.kind == "attention")
    print(f"survey bundle: {len(bundle.items)} items ({n_att} attention checks) written to {bundle.root}")
    if cfg.platform != "none":
        from .crowd import study_link

        c = bundle.config
        print(f"survey bundle: {cfg.platform} study link {study_link(cfg.platform, 'http://HOST:PORT/')}; "
              f"completion code {c.completion_code}" + (f", then {c.completion_url}" if c.completion_url else ""))
    return 0


def _open_existing(db: str):
    """A store for an existing survey database; a missing file or a database without a survey is an InputError."""
    from sqlalchemy import inspect
    from sqlalchemy.engine import make_url

    from .storage import normalise_url, open_store, redact_url

    url = normalise_url(db)
    if url.startswith("sqlite"):
        path = make_url(url).database
        if path and path != ":memory:" and not Path(path).exists():
            raise InputError("no such database file", field="db", value=path)
    store = open_store(url)
    try:
        tables = set(inspect(store.engine).get_table_names())
    except Exception as e:  # driver-level failure: unreachable server, bad credentials
        raise InputError(f"cannot open the database: {e}", field="db", value=redact_url(url)) from None
    if not {"items", "raters", "assignments", "answers"} <= tables:
        raise InputError("holds no survey (run `sculpt survey serve` on it first)", field="db", value=redact_url(url))
    return store


def cmd_export(args: argparse.Namespace) -> int:
    from datetime import datetime, timezone

    from pipeline.common.io import write_json

    from .storage import redact_url

    store = _open_existing(args.db)
    store.create_schema()  # an older database gains the columns the export reads
    out = Path(args.out)
    n = store.export_csv(out, drop_attention=args.drop_attention, drop_failed_raters=args.drop_failed_raters)
    design = design_path(out)
    n_design = store.export_design_csv(design)  # every assignment, whatever the --drop options
    write_json(out.with_name(out.name + ".meta.json"), {
        "db": redact_url(store.url), "rows": n, "drop_attention": args.drop_attention,
        "drop_failed_raters": args.drop_failed_raters, "design": design.name, "design_rows": n_design,
        "design_config": store.design_config(), "withdrawals": len(store.withdrawals()), "survey": store.meta(),
        "exported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": ["sculpt", *sys.argv[1:]],
    })
    print(f"{n} ratings written to {out} (the design, {n_design} assignments: {design})")
    return 0


def design_path(out: Path) -> Path:
    """Where the design table goes beside a ratings export: X.csv -> X.design.csv."""
    stem = out.name[: -len(".csv")] if out.name.endswith(".csv") else out.name
    return out.with_name(stem + ".design.csv")


def cmd_withdraw(args: argparse.Namespace) -> int:
    store = _open_existing(args.db)
    store.create_schema()  # an older database gains the withdrawals table
    n = store.withdraw(args.rater, reason=args.reason, by="sculpt survey withdraw")
    print(f"withdrew rater {args.rater}: {n} answers and the rater's assignments removed "
          f"(recorded in the withdrawals table)")
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    store = _open_existing(args.db)
    store.create_schema()  # an older database gains the columns status reads
    raters = store.rater_progress()
    console = Console()
    n_withdrawn = sum(r["withdrawn_at"] is not None for r in raters)
    k = store.design_config()["items_per_rater"]
    t = Table(title=f"Survey progress: {len(raters)} raters, {sum(r['finished_at'] is not None for r in raters)} "
                    f"finished, {n_withdrawn} withdrawn; {'every item' if k is None else f'{k} shape items'} "
                    f"per rater")
    platforms = any(r["platform"] != "none" for r in raters)  # columns shown only when they say something
    t.add_column("rater", no_wrap=True, min_width=max([5, *(len(r["rater_id"]) for r in raters)]))
    for col in ("platform",) * platforms + ("answered", "started", "last answer", "finished", "attention") \
            + ("withdrawn",) * bool(n_withdrawn):
        t.add_column(col, justify="right" if col == "answered" else "left")
    for r in raters:
        att = {None: "-", True: "passed", False: "FAILED"}[r["attention_passed"]]
        t.add_row(r["rater_id"], *([r["platform"]] if platforms else []), f"{r['answered']}/{r['assigned']}",
                  r["started_at"][:19], (r["last_answer_at"] or "-")[:19], (r["finished_at"] or "-")[:19], att,
                  *([(r["withdrawn_at"] or "-")[:19]] if n_withdrawn else []))
    console.print(t)
    withdrawals = store.withdrawals()
    if withdrawals:
        wt = Table(title="Withdrawals")
        for col in ("rater", "withdrawn at", "answers removed", "reason", "by"):
            wt.add_column(col)
        for w in withdrawals:
            wt.add_row(w["rater_id"], w["withdrawn_at"][:19], str(w["answers_removed"]), w["reason"], w["by"])
        console.print(wt)
    if args.items:
        it = Table(title="Per item")
        for col in ("item", "kind", "shape", "source", "raters done"):
            it.add_column(col)
        for r in store.item_progress():
            it.add_row(r["item_id"], r["kind"], r["shape"], r["source"], f"{r['raters_done']}/{r['raters_assigned']}")
        console.print(it)
    return 0


def streamlit_command(bundle: str, db: str | None, address: str, port: int) -> list[str]:
    """The command line that runs the app under Streamlit (``db`` None: the app reads SURVEY_DB).

    Raters never see an error's details (``client.showErrorDetails none``): they go to the server log.
    """
    return [sys.executable, "-m", "streamlit", "run", str(APP),
            "--server.address", address, "--server.port", str(port), "--server.headless", "true",
            "--browser.gatherUsageStats", "false", "--server.fileWatcherType", "none",
            "--client.toolbarMode", "minimal", "--client.showErrorDetails", "none",
            "--", "--bundle", bundle, *(["--db", db] if db else [])]


STOP_GRACE_S = 10.0  # after forwarding SIGTERM/SIGINT, how long Streamlit gets before SIGKILL


def _die_with_parent() -> None:  # runs in the child before exec: SIGKILL it when `sculpt` dies
    # SIGKILL, not SIGTERM: a Streamlit whose stdout pipe went away with its parent cannot stop on
    # SIGTERM (its handler's "Stopping..." raises BrokenPipeError) and would run on, orphaned
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def check_port_free(address: str, port: int) -> None:
    """Bind ``address:port`` once (as the server will, with SO_REUSEADDR) and let go; a port in use,
    a privileged port or an address this machine does not have is an InputError."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(address, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as e:
        raise InputError(f"cannot listen on this address: {e.strerror}", field="address", value=address) from None
    for family, kind, proto, _name, sockaddr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(sockaddr)
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    raise InputError(f"port {port} is already in use on {address}; choose another --port",
                                     field="port", value=port) from None
                if e.errno == errno.EACCES:
                    raise InputError(f"port {port} needs privileges; choose one above 1023", field="port",
                                     value=port) from None
                if e.errno == errno.EAFNOSUPPORT:
                    continue
                raise InputError(f"cannot listen on {address}: {e.strerror}", field="address", value=address) from None


def _prepare_database(db: str, bundle) -> int:
    """Create the schema and load the bundle's items; returns how many were added. A database that
    cannot be created or opened (a path under /proc, a file as its folder, a file that is not a
    database, an unreachable server) is an InputError naming it."""
    from sqlalchemy.exc import SQLAlchemyError

    from pipeline.common.config import to_dict

    from .storage import open_store, redact_url

    store = None
    try:
        store = open_store(db, create=True)
        return store.load_items(bundle.items, bundle_seed=bundle.seed, bundle_config=to_dict(bundle.config))
    except (FileExistsError, NotADirectoryError) as e:
        raise InputError(f"cannot create the database: {e.filename or 'a folder on its path'} is a file, "
                         "not a folder", field="db", value=redact_url(db)) from None
    except OSError as e:
        where = f" ({e.filename})" if getattr(e, "filename", None) else ""
        raise InputError(f"cannot create the database: {e.strerror or e}{where}", field="db",
                         value=redact_url(db)) from None
    except SQLAlchemyError as e:
        reason = " ".join(str(getattr(e, "orig", None) or e).split()) or type(e).__name__
        raise InputError(f"cannot open the database: {reason}", field="db", value=redact_url(db)) from None
    finally:
        if store is not None:
            store.dispose()


def cmd_serve(args: argparse.Namespace) -> int:
    from sqlalchemy.engine import make_url

    from .bundle import load_bundle
    from .settings import ENV_DB, admin_password, blank_admin_password
    from .storage import normalise_url, redact_url

    if not 0 < args.port < 65536:
        raise InputError("must be 1..65535", field="port", value=args.port)
    bundle = load_bundle(args.bundle)
    blank = blank_admin_password()
    if blank:
        raise InputError("the admin password is set but blank: set a real one, or unset it to serve without "
                         "the admin page", field=blank)
    check_port_free(args.address, args.port)  # before the database: a busy port creates nothing
    db = normalise_url(args.db)
    added = _prepare_database(db, bundle)
    print(f"survey: {len(bundle.items)} items ({'loaded now' if added else 'already loaded'}) in {redact_url(db)}",
          flush=True)
    print(f"survey: serving on http://{args.address}:{args.port}/ "
          f"(admin page: {'/admin' if admin_password() else 'off, set SURVEY_ADMIN_PASSWORD to enable'})",
          flush=True)
    if bundle.config.platform != "none":
        from .crowd import study_link

        link = study_link(bundle.config.platform, f"http://{args.address}:{args.port}/")
        print(f"survey: {bundle.config.platform} study link: {link}", flush=True)
    # a URL with a password travels in the environment, never on a command line others can read
    env = dict(os.environ)
    secret_url = make_url(db).password is not None
    if secret_url:
        env[ENV_DB] = db
    cmd = streamlit_command(str(Path(args.bundle).resolve()), None if secret_url else db, args.address, args.port)
    child = subprocess.Popen(cmd, env=env, preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    stopping: list[int] = []

    def forward(signum, _frame):
        if child.poll() is None:
            child.send_signal(signum)
            stopping.append(signum)

    old = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGINT)}
    deadline = None
    try:
        while True:
            try:
                rc = child.wait(timeout=1.0)  # a timeout, so a stop that hangs is noticed
                break
            except subprocess.TimeoutExpired:
                if stopping and deadline is None:
                    deadline = time.monotonic() + STOP_GRACE_S
                if deadline is not None and time.monotonic() > deadline:  # asked to stop and did not
                    child.kill()
                    rc = child.wait()
                    break
            except KeyboardInterrupt:
                continue
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if rc in (0, -signal.SIGTERM, -signal.SIGINT) or (stopping and rc == -signal.SIGKILL):
        return 0
    return rc
