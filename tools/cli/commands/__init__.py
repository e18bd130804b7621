"""One module a command (``navhil NAME`` is NAME.py; ``import`` is ``import_.py``), each with
``add_parser(sub)`` and the ``run(args)`` it sets: the command's arguments, its printing and its exit
codes. The work is the library's (``tools.capture``, ``tools.logger``, ``firmware_sim``, ``fusion``);
what commands share to show it is beside this package (``tools.cli.arguments``, ``tables``, ``plots``).
No module here imports another module here."""
