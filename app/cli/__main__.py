from scanqc.app.cli import main

main()
