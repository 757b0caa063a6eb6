"""``python -m renderconf``: the same as the ``renderconf`` command."""

from renderconf.cli import main

main()
