"""``hapose config show`` and ``hapose config list``: the presets, resolved."""

from __future__ import annotations

import typer

from hapose.cli.common import handle_errors

config_app = typer.Typer(
    help="The presets: which command reads each, and every key of one as it resolves.",
    no_args_is_help=True,
)


@config_app.command("show", epilog="Example: hapose config show cpu > my.yaml")
@handle_errors
def show(
    preset: str = typer.Argument(..., help="A preset (fast, sim, cpu, cpu-paper, paper) or a YAML file."),
) -> None:
    """Print a preset (or YAML file) as YAML with every key filled in, as its command resolves it."""
    import yaml

    from hapose.pipelines.presets import preset_commands, resolve_preset_config

    resolved = resolve_preset_config(preset)
    name = resolved.path.stem if resolved.path.parent.resolve() == _preset_dir() else str(resolved.path)
    commands = " and ".join(f"'{c}'" for c in preset_commands(name, resolved.kinds))
    typer.echo(f"# {name}, every key resolved; read by {commands}")
    typer.echo(yaml.dump(resolved.sections, Dumper=_dumper(), sort_keys=False), nl=False)


@config_app.command("list", epilog="Example: hapose config list")
@handle_errors
def list_() -> None:
    """List the presets, each with the command that reads it."""
    from hapose.config import PRESET_KINDS
    from hapose.pipelines.presets import list_presets

    rows = list_presets()
    width = max(len(name) for name, _, _ in rows)
    kind_width = max(len(", ".join(PRESET_KINDS[k].name for k in kinds)) for _, kinds, _ in rows)
    for name, kinds, commands in rows:
        kind = ", ".join(PRESET_KINDS[k].name for k in kinds)
        typer.echo(f"{name:<{width}}  {kind:<{kind_width}}  {'; '.join(commands)}".rstrip())


def _flow_leaf_lists(dumper, data: list):
    # [32, 64] on one line, as the presets write their lists of numbers
    flow = all(not isinstance(v, dict | list) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


def _dumper():
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    Dumper.add_representer(list, _flow_leaf_lists)
    return Dumper


def _preset_dir():
    from hapose.config import PRESET_DIR

    return PRESET_DIR.resolve()
