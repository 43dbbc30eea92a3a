from selfdev_torch.cli import main

main()
