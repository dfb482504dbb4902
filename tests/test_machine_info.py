"""What a manifest and an evaluation run say of the machine (io/output.py)."""
from vipfluid.io.output import boot_id, cpu_detail, machine_info


def test_cpu_detail_names_the_generation_and_caches_that_a_vms_model_name_leaves_out(tmp_path):
    (tmp_path / "cpuinfo").write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
                                      "model name\t: AMD EPYC\nstepping\t: 1\n\nprocessor\t: 1\ncpu family\t: 25\n")
    for i, (level, kind, size) in enumerate([(1, "Data", "48K"), (1, "Instruction", "32K"), (2, "Unified", "1024K"),
                                             (3, "Unified", "32768K")]):
        d = tmp_path / "cache" / f"index{i}"
        d.mkdir(parents=True)
        for name, v in (("level", level), ("type", kind), ("size", size)):
            (d / name).write_text(f"{v}\n")
    assert cpu_detail(tmp_path / "cpuinfo", tmp_path / "cache") == \
        "family 26 model 2 stepping 1; L1d 48K L1i 32K L2 1024K L3 32768K"
    assert cpu_detail(tmp_path / "none", tmp_path / "none") is None
    assert machine_info().get("cpu_detail") == cpu_detail()


def test_boot_id_tells_one_boot_of_a_vm_from_another(tmp_path):
    """eval/report.py: machines() reads it; a host name and CPU model do not tell two VMs apart."""
    (tmp_path / "boot_id").write_text("e295df1a-3a8d-4fd0-8414-d152e96a79ea\n")
    assert boot_id(tmp_path / "boot_id") == "e295df1a-3a8d-4fd0-8414-d152e96a79ea"
    assert boot_id(tmp_path / "none") is None
    assert machine_info().get("boot_id") == boot_id()
