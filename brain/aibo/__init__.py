"""The IMRL brain on the Aibo: the abstract state of Fig. 4 (``state``), the skills of Fig. 3
(``skills``), the agent loop and its hill-climbers (``agent``), the paper's experiments
(``experiments``), Figs. 5-8 (``plots``) and ``aibo experiment`` / ``aibo plot`` (``cli``)."""
