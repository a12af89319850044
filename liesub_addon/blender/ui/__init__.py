"""The user interface (thin, imported only when the add-on registers): :mod:`.panels`
(sidebar panel, menus), :mod:`.operators` and :mod:`.control_ops` (the operators),
:mod:`.preferences` (defaults), :mod:`.preview` (viewport tripods) and :mod:`.live`
(the preview while control keys are edited).
"""
