"""mkdocs hooks: the CLI reference from the typer app and the REST reference from the OpenAPI schema; the
``scanqc`` import name is laid out for mkdocstrings by scripts/pkgnames.sh (the folders are mapped, not nested)."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def on_startup(command, dirty) -> None:
    """The import names as links (scripts/pkgnames.sh; setup.sh runs it too), so mkdocstrings finds ``scanqc``."""
    import subprocess

    subprocess.run(["bash", str(ROOT / "scripts" / "pkgnames.sh")], check=True)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if "<!-- generated: cli -->" in markdown:
        markdown = markdown.replace("<!-- generated: cli -->", cli_reference())
    if "<!-- generated: rest -->" in markdown:
        markdown = markdown.replace("<!-- generated: rest -->", rest_reference())
    return markdown


def _cell(text) -> str:
    return " ".join(str(text or "").split()).replace("|", "\\|")


def cli_reference() -> str:
    """Every command and option of ``scanqc``, read from the typer app itself (what ``--help`` prints)."""
    import typer.main

    from scanqc.app.cli import app

    root = typer.main.get_command(app)
    out: list[str] = []

    Context = root.context_class  # typer's own (vendored) click

    def walk(cmd, path: list[str]) -> None:
        if hasattr(cmd, "list_commands"):
            for name in cmd.list_commands(Context(cmd)):
                walk(cmd.get_command(Context(cmd), name), [*path, name])
            return
        ctx = Context(cmd, info_name=" ".join(path))
        out.append(f"## `{' '.join(path)}`\n\n{_cell(cmd.help)}\n\n```\n{cmd.get_usage(ctx)}\n```\n")
        rows = []
        for p in cmd.params:
            if p.name == "help":
                continue
            opts = [*p.opts, *getattr(p, "secondary_opts", [])]
            names = ", ".join(f"`{o}`" for o in opts) if opts[0].startswith("-") else f"`{(p.name or '').upper()}`"
            default = "" if p.default in (None, False, ()) or callable(p.default) else f"`{p.default}`"
            rows.append(
                f"| {names} | {_cell(getattr(p, 'display_type', '') or getattr(p, 'metavar', ''))} | {default} | "
                f"{_cell(getattr(p, 'help', ''))} |"
            )
        if rows:
            out.append("| argument / option | type | default | what |\n|---|---|---|---|\n" + "\n".join(rows) + "\n")

    walk(root, ["scanqc"])
    return "\n".join(out)


def _schema_type(s: dict, schemas: dict) -> str:
    if "$ref" in s:
        return s["$ref"].rsplit("/", 1)[-1]
    if "anyOf" in s:
        return " or ".join(_schema_type(x, schemas) for x in s["anyOf"])
    if s.get("type") == "array":
        return f"array of {_schema_type(s.get('items', {}), schemas)}"
    if s.get("format") == "binary":
        return "file"
    return s.get("type", "any")


def rest_reference() -> str:
    """Every endpoint of the API, its form fields and its answers, from the application's OpenAPI schema."""
    from scanqc.app.api.app import create_app

    spec = create_app().openapi()
    schemas = spec.get("components", {}).get("schemas", {})
    out: list[str] = [f"OpenAPI {spec['openapi']}, API version {spec['info']['version']}.\n"]
    for path, methods in spec["paths"].items():
        for method, op in methods.items():
            out.append(f"## `{method.upper()} {path}`\n\n{_cell(op.get('summary'))}\n\n{op.get('description', '')}\n")
            rows = [
                f"| `{p['name']}` | {p['in']} | {_schema_type(p.get('schema', {}), schemas)} | "
                f"{'yes' if p.get('required') else ''} | {_cell(p.get('description'))} |"
                for p in op.get("parameters", [])
            ]
            for media, body in op.get("requestBody", {}).get("content", {}).items():
                ref = body.get("schema", {})
                form = schemas.get(ref.get("$ref", "").rsplit("/", 1)[-1], ref)
                for name, f in form.get("properties", {}).items():
                    default = f" (default `{json.dumps(f['default'])}`)" if "default" in f else ""
                    rows.append(
                        f"| `{name}` | {media} | {_schema_type(f, schemas)} | "
                        f"{'yes' if name in form.get('required', []) else ''} | "
                        f"{_cell(f.get('description'))}{default} |"
                    )
            if rows:
                out.append("| field | in | type | required | what |\n|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
            answers = [
                f"`{code}` {_cell(r.get('description'))}"
                + (f" ({', '.join(r['content'])})" if r.get("content") else "")
                for code, r in op.get("responses", {}).items()
            ]
            out.append("Answers: " + "; ".join(answers) + ".\n")
    return "\n".join(out)
