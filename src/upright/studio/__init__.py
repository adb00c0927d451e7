"""upright studio: design, tune and watch the robot in the browser (``upright studio``).

A thin layer on the library: :mod:`upright.studio.workspace` holds the config as the user's
document and computes what the page shows with the calls the command line makes;
:mod:`upright.studio.page` draws it with NiceGUI (the ``studio`` extra, imported only here);
:mod:`upright.studio.live` follows a running loop's telemetry log and sends the drive pad's
commands to ``upright run --udp``.
"""
