"""The application around the library: :mod:`~kincontact.app.cli` (the ``kincontact`` command),
:mod:`~kincontact.app.demo`, :mod:`~kincontact.app.plots` and :mod:`~kincontact.app.resultplots` (figures),
:mod:`~kincontact.app.view` (the 3-D HTML view). The heavy parts are imported inside the commands, so
``kincontact --help`` and input errors stay fast.
"""
