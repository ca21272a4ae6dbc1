from setuptools import setup

package_name = 'auv_dive_mpc'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='AUV dive SIL maintainers',
    maintainer_email='auv-dive@example.org',
    description='MPC-NMOL (model predictive control with online linearisation, Hildreth QP) and the NMPC baseline for AUV diving, and the controller node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpc_node = auv_dive_mpc.node:main'
        ],
    },
)
