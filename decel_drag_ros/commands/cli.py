"""
``decel-drag``: the command-line entry point and its subcommands.

Each subcommand lives in the module named in :data:`SUBCOMMANDS`, which provides
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only when their
subcommand runs, so ``decel-drag --help`` stays fast and a missing optional dependency of one
subcommand cannot break the others.
"""
import argparse
import importlib
import sys

from ..errors import CliError, DecelDragError  # noqa: F401  (re-exported)

#: subcommand -> (module, one-line help)
SUBCOMMANDS = {
    'demo': ('decel_drag_ros.commands.demo',
             'replay a bundled drop and print its estimate beside the truth'),
    'simulate': ('decel_drag_ros.commands.simulate', 'simulate a drop and record it as MCAP'),
    'replay': ('decel_drag_ros.commands.replay', 'run the estimator offline over a recording'),
    'fit': ('decel_drag_ros.commands.fit',
            'fit the whole recording of a drop (inflation, drag law, sensor lag, riser) with '
            'standard errors'),
    'campaign': ('decel_drag_ros.commands.campaign',
                 'replay a campaign of simulated drops and print the accuracy distribution'),
    'play': ('decel_drag_ros.ros.play', 'publish a recording over DDS'),
    'record': ('decel_drag_ros.ros.record', 'record live topics into an MCAP recording'),
    'import': ('decel_drag_ros.commands.import_log',
               'turn a CSV field log into an MCAP recording'),
    'report': ('decel_drag_ros.commands.report',
               "render the paper's figures and Table 3 from recordings"),
    'bench': ('decel_drag_ros.bench.bench',
              'measure the node and the replay against rclpy and mcap'),
}


def build_parser() -> argparse.ArgumentParser:
    """Return the ``decel-drag`` argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(prog='decel-drag',
                                     description=__doc__.strip().splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, (module, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv=None) -> int:
    """Run ``decel-drag COMMAND ...``; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in SUBCOMMANDS:
        build_parser().parse_args(argv)  # prints usage (and exits) for --help or unknown commands
        return 2
    name, rest = argv[0], argv[1:]
    module_name, help_text = SUBCOMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f'decel-drag {name}', description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except CliError as exc:
        print(f'decel-drag {name}: error: {exc}', file=sys.stderr)
        return exc.status
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    # ``python -m decel_drag_ros.commands.cli``: run the package's module, not this ``__main__``
    # copy, so that the package's ``errors.CliError`` is the class caught in main()
    from decel_drag_ros.commands.cli import main as package_main
    sys.exit(package_main())
