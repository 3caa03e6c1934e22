"""What a command says on stderr besides its progress: warnings, each once."""

from __future__ import annotations

import sys


def warn(args, message: str) -> None:
    """Print ``mecjax COMMAND: warning: MESSAGE`` on stderr, once per message and run.

    Args:
        args: the run's parsed arguments (``args.command`` names the command;
            the messages already printed are kept on it, so a warning the
            command reports and the library also raised prints once).
        message: the warning, one line.
    """
    seen = vars(args).setdefault("_warned", set())
    text = " ".join(str(message).split())
    if text in seen:
        return
    seen.add(text)
    print(f"mecjax {getattr(args, 'command', None) or 'mecjax'}: warning: {text}", file=sys.stderr, flush=True)
